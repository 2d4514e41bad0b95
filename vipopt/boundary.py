"""Feasibility boundaries along one parameter, by bracketing and bisection.

A boundary is where a requirement starts to hold for good as the parameter rises: the smallest
value above which the predicate holds on every scanned point. It is bracketed on a logarithmic
scan (which also guards against predicates that switch more than once) and then bisected in log
space to a relative tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Threshold", "lower_threshold", "trace_boundaries"]


@dataclass(frozen=True)
class Threshold:
    """Lowest parameter value from which a predicate holds.

    Attributes
    ----------
    value : float
        The boundary; ``lo`` when the predicate holds over the whole range, NaN when it holds
        nowhere on the scan (see ``status``).
    status : str
        ``"found"``, ``"holds_everywhere"`` or ``"never_holds"``.
    evaluations : int
    """

    value: float
    status: str
    evaluations: int


def lower_threshold(predicate, lo, hi, scan_points=13, rtol=1e-4):
    """Smallest x in [lo, hi] with predicate(x') true for every scanned x' >= x.

    Parameters
    ----------
    predicate : callable
        x -> bool.
    lo, hi : float
        Positive range, scanned logarithmically.
    scan_points : int
    rtol : float
        Relative width of the final bracket.

    Returns
    -------
    Threshold
    """
    xs = np.geomspace(lo, hi, scan_points)
    ok = [bool(predicate(x)) for x in xs]
    n = len(xs)
    if not ok[-1]:
        return Threshold(math.nan, "never_holds", n)
    k = n - 1
    while k > 0 and ok[k - 1]:
        k -= 1
    if k == 0:
        return Threshold(float(lo), "holds_everywhere", n)
    a, b = math.log(xs[k - 1]), math.log(xs[k])  # predicate false at a, true at b
    while b - a > rtol:
        mid = 0.5 * (a + b)
        n += 1
        if predicate(math.exp(mid)):
            b = mid
        else:
            a = mid
    return Threshold(math.exp(b), "found", n)


def trace_boundaries(evaluator, along_values, lo, hi, scale="log", find="min", scan_points=13, rtol=1e-5,
                     quiet=True):
    """Boundaries of a requirement in one parameter at many values of another, all at once.

    Parameters
    ----------
    evaluator : object
        ``holds(a, s) -> (ok, table)`` for arrays of (along, search) pairs, evaluated together;
        ``limiting(table, i) -> str`` names what fails in row i.
    along_values : array_like
    lo, hi : float
        Search range.
    scale : {"log", "linear"}
        Scan and bisection spacing.
    find : {"min", "max"}
        ``"min"``: the lowest value from which the requirement holds on every scanned value up
        to ``hi``; ``"max"``: the highest value up to which it holds from ``lo``.
    scan_points : int
    rtol : float
        Final bracket width, relative (log scale) or as a fraction of ``hi - lo`` (linear).
    quiet : bool
        No progress bar (one step for the scan, one per bisection round).

    Returns
    -------
    dict of ndarray
        ``value`` (the feasible end of the final bracket; ``lo`` or ``hi`` when the requirement
        holds everywhere, NaN when it never holds at the end of the range it must hold at),
        ``status`` (``found``, ``holds_everywhere``, ``never_holds``), ``bracket_low``,
        ``bracket_high``, ``evaluations`` and ``limiting`` (requirements failing at the
        infeasible end of the bracket).
    """
    a = np.asarray(along_values, float)
    n = len(a)
    to_u = (lambda x: np.log(x)) if scale == "log" else (lambda x: (np.asarray(x) - lo) / (hi - lo))
    from_u = (lambda u: np.exp(u)) if scale == "log" else (lambda u: lo + np.asarray(u) * (hi - lo))
    s = from_u(np.linspace(to_u(lo), to_u(hi), scan_points))
    s[0], s[-1] = lo, hi  # exactly: exp(log(x)) may step past a limit the design file enforces
    from .progress import progress

    rounds = int(math.ceil(math.log2(max(abs(to_u(s[1]) - to_u(s[0])) / rtol, 2.0))))
    bar = progress(None, quiet, "boundary", total=1 + rounds, unit="rounds")
    ok, scan_table = evaluator.holds(np.repeat(a, scan_points), np.tile(s, n))
    bar.update()
    ok = ok.reshape(n, scan_points)
    value = np.full(n, math.nan)
    status = np.empty(n, dtype=object)
    good_u, bad_u = np.full(n, math.nan), np.full(n, math.nan)  # feasible and infeasible bracket ends
    limiting = [""] * n
    evaluations = np.full(n, scan_points)
    for i in range(n):
        row = ok[i] if find == "min" else ok[i, ::-1]  # "max" is "min" on the reversed scan
        ss = s if find == "min" else s[::-1]
        if not row[-1]:
            status[i] = "never_holds"
            limiting[i] = evaluator.limiting(scan_table, i * scan_points + (scan_points - 1 if find == "min" else 0))
            continue
        k = scan_points - 1
        while k > 0 and row[k - 1]:
            k -= 1
        if k == 0:
            status[i], value[i] = "holds_everywhere", ss[0]
            continue
        status[i] = "found"
        good_u[i], bad_u[i] = to_u(ss[k]), to_u(ss[k - 1])
    active = np.flatnonzero(status == "found")
    while active.size and np.any(np.abs(good_u[active] - bad_u[active]) > rtol):
        act = active[np.abs(good_u[active] - bad_u[active]) > rtol]
        mid = 0.5 * (good_u[act] + bad_u[act])
        moved = (mid != good_u[act]) & (mid != bad_u[act])  # a bracket at float resolution is done
        act, mid = act[moved], mid[moved]
        if not act.size:
            break
        holds, _ = evaluator.holds(a[act], from_u(mid))
        good_u[act] = np.where(holds, mid, good_u[act])
        bad_u[act] = np.where(holds, bad_u[act], mid)
        evaluations[act] += 1
        active = act
        bar.update()
    bar.close()
    found = np.flatnonzero(status == "found")
    lo_b, hi_b = np.full(n, math.nan), np.full(n, math.nan)
    if found.size:
        value[found] = from_u(good_u[found])
        ends = np.sort(from_u(np.column_stack([good_u[found], bad_u[found]])), axis=1)
        lo_b[found], hi_b[found] = ends[:, 0], ends[:, 1]
        _, t = evaluator.holds(a[found], from_u(bad_u[found]))
        evaluations[found] += 1
        for j, i in enumerate(found):
            limiting[i] = evaluator.limiting(t, j)
    return {"value": value, "status": status.astype(str), "bracket_low": lo_b, "bracket_high": hi_b,
            "evaluations": evaluations, "limiting": limiting}
