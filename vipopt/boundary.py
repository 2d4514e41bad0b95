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

__all__ = ["Threshold", "lower_threshold"]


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
