"""An uncertainty box around a design, its worst case, and the verification of a robust design.

The box (:class:`UncertaintyBox`) holds the tolerances a design is built and flown with:

- each strut's stiffness and damping, independently: k_i (1 + t_k u_i), c_i (1 + t_c u_{N+i});
- the arrays' fundamental frequency: f (1 + t_f u_f) (higher modes keep their ratios);
- the arrays' damping ratio: zeta (a + (b - a) (u_z + 1) / 2), a factor range [a, b];
- the bus principal inertias: I = R diag(lambda) R^T -> R diag(lambda (1 + t_I u_I)) R^T, the
  principal axes kept (so the inertia stays positive definite for t_I < 1);
- any scalar design key, as in sweeps (``design_keys``, ``section.key`` to a relative
  tolerance): the design's value, every item of a per-axis or per-strut key alike, times
  (1 + t u);

with u in [-1, 1]^d the normalised point (d = 2N + 5 + K for K design keys; a zero tolerance
leaves its coordinates inert). :meth:`UncertaintyBox.evaluate` evaluates any number of points at
once by the batched evaluator: :meth:`UncertaintyBox.inputs` turns points into
:class:`vipopt.batch.BatchInputs` (the PID gains and the derivative filter among the keys
included), and points that differ in another key go to it in groups of equal values.
:meth:`UncertaintyBox.scenario` gives the same quantities as CasADi expressions for the scenario
constraints of a robust co-design (:class:`vipopt.optimize.CoDesignProblem` with
``uncertainty``); a scenario's other keys are fixed when it is added (the solver is rebuilt).

:func:`search_worst` finds, for every requirement, the point of the box with the smallest
relative slack: the box's corners (all of them, or a random sample when there are too many),
random interior points, then a coordinate pattern search from the worst ones. :func:`verify`
checks a design on every corner and at least 10 000 random points.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from . import schema
from .control_law import CONTROLLER_KEYS

__all__ = ["UncertaintyBox", "search_worst", "worst_case", "verify", "WorstCase", "MAX_EXACT_CORNERS"]

#: Boxes with at most this many corners have all of them searched; beyond, a random sample.
MAX_EXACT_CORNERS = 2 ** 17


def _key(name):
    return f"[robust.uncertainty] {name}"


@dataclass(frozen=True)
class UncertaintyBox:
    """Tolerances around a design (module docstring); every one defaults to none.

    Attributes
    ----------
    strut_stiffness_rel_tol, strut_damping_rel_tol : float
        Relative half-width, per strut independently, in [0, 1).
    array_fundamental_rel_tol : float
        Relative half-width of the arrays' fundamental frequency, in [0, 1).
    array_damping_factor_range : (float, float)
        Factors on the arrays' damping ratio, 0 < a <= b.
    bus_inertia_rel_tol : float
        Relative half-width of each bus principal inertia, in [0, 1).
    design_keys : tuple of (str, float)
        Scalar design keys (``section.key``, as in sweeps) and their relative half-widths in
        [0, 1).
    """

    strut_stiffness_rel_tol: float = 0.0
    strut_damping_rel_tol: float = 0.0
    array_fundamental_rel_tol: float = 0.0
    array_damping_factor_range: tuple = (1.0, 1.0)
    bus_inertia_rel_tol: float = 0.0
    design_keys: tuple = ()

    def __post_init__(self):
        for name in ("strut_stiffness_rel_tol", "strut_damping_rel_tol", "array_fundamental_rel_tol",
                     "bus_inertia_rel_tol"):
            v = schema.number(getattr(self, name), _key(name), "nonnegative")
            if not v < 1.0:
                schema.fail(_key(name), "a relative tolerance below 1 (the value must stay positive)", v)
            object.__setattr__(self, name, v)
        r = schema.array(self.array_damping_factor_range, _key("array_damping_factor_range"), (2,),
                         "[lower, upper] factors", "positive")
        if not r[0] <= r[1]:
            schema.fail(_key("array_damping_factor_range"), "lower <= upper", list(r))
        object.__setattr__(self, "array_damping_factor_range", (float(r[0]), float(r[1])))
        keys = self.design_keys.items() if isinstance(self.design_keys, dict) else self.design_keys
        out = []
        for name, tol in keys:
            key = _key(f"design_keys {name}")
            if name not in _design_key_names():
                schema.fail(key, "a scalar design key written section.key (as in sweeps) other than the box's own "
                            "quantities and the requirements", name)
            v = schema.number(tol, key, "nonnegative")
            if not v < 1.0:
                schema.fail(key, "a relative tolerance below 1 (the value must stay positive)", v)
            out.append((name, v))
        if len({n for n, _ in out}) != len(out):
            schema.fail(_key("design_keys"), "each key once", [n for n, _ in out])
        object.__setattr__(self, "design_keys", tuple(out))

    def dimension(self, n_struts):
        """Length d of a normalised point: 2 N + 5 + K."""
        return 2 * n_struts + 5 + len(self.design_keys)

    def active(self, n_struts):
        """Which coordinates move anything (a zero tolerance leaves its coordinates inert)."""
        N = n_struts
        a, b = self.array_damping_factor_range
        return np.concatenate([np.full(N, self.strut_stiffness_rel_tol > 0), np.full(N, self.strut_damping_rel_tol > 0),
                               [self.array_fundamental_rel_tol > 0, b > a], np.full(3, self.bus_inertia_rel_tol > 0),
                               [t > 0 for _, t in self.design_keys]]).astype(bool)

    def _parts(self, u, N):
        return u[..., :N], u[..., N:2 * N], u[..., 2 * N], u[..., 2 * N + 1], u[..., 2 * N + 2:2 * N + 5]

    def _key_factors(self, u, N):
        """Factor (n, K) of each design key at the points u (n, d)."""
        tol = np.array([t for _, t in self.design_keys], float)
        return 1.0 + tol[None] * np.atleast_2d(u)[:, 2 * N + 5:]

    def _split_keys(self):
        """Indices of the design keys the batched path varies (the PID gains, the filter) and of
        the others."""
        from .parameters import BATCH_KEYS

        batch = [j for j, (n, _) in enumerate(self.design_keys) if n in BATCH_KEYS]
        return batch, [j for j in range(len(self.design_keys)) if j not in batch]

    def with_keys(self, design, factors):
        """``design`` with each design key times its factor (every item of a per-item key)."""
        import dataclasses

        sections = {}
        for (name, _), f in zip(self.design_keys, factors):
            section, key = name.split(".", 1)
            if section == "arrays":
                arrays = sections.get("arrays", design.arrays)
                sections["arrays"] = tuple(dataclasses.replace(a, **{key: _scaled(getattr(a, key), f)}) for a in arrays)
            else:
                obj = sections.get(section, getattr(design, section))
                sections[section] = dataclasses.replace(obj, **{key: _scaled(getattr(obj, key), f)})
        return design.replace(**sections) if sections else design

    def design_at(self, design, u):
        """The full :class:`~vipopt.design.Design` at one normalised point."""
        u = np.asarray(u, float)
        N = design.struts.count
        _, other = self._split_keys()
        factors = np.ones(len(self.design_keys))
        factors[other] = self._key_factors(u, N)[0, other]
        return self.inputs(design, u[None]).design(self.with_keys(design, factors), 0)

    def evaluate(self, design, points, chunk=128):
        """Requirement name to its values at the normalised points (n, d), and the verdicts
        (n,): the batched evaluator, once per group of points with equal values of the keys it
        does not vary."""
        from .batch import evaluate_batch

        U = np.atleast_2d(np.asarray(points, float))
        N = design.struts.count
        _, other = self._split_keys()
        if not other:
            result = evaluate_batch(design, self.inputs(design, U), chunk=chunk)
            return result.requirement_values(), result.feasible
        factors = self._key_factors(U, N)
        groups, inverse = np.unique(factors[:, other], axis=0, return_inverse=True)
        values, feasible = None, np.zeros(len(U), bool)
        for g, row in enumerate(groups):
            rows = np.nonzero(inverse.ravel() == g)[0]
            full = np.ones(len(self.design_keys))
            full[other] = row
            d_g = self.with_keys(design, full)
            result = evaluate_batch(d_g, self.inputs(d_g, U[rows]), chunk=chunk)
            vals = result.requirement_values()
            if values is None:
                values = {k: np.empty(len(U)) for k in vals}
            for k, v in vals.items():
                values[k][rows] = v
            feasible[rows] = result.feasible
        return values, feasible

    def damping_factor(self, u_z):
        a, b = self.array_damping_factor_range
        return a + (b - a) * (u_z + 1.0) / 2.0

    def inputs(self, design, points):
        """BatchInputs of the designs at the normalised points (n, d) of the box around ``design``."""
        from .batch import BatchInputs

        U = np.atleast_2d(np.asarray(points, float))
        N = design.struts.count
        uk, uc, uf, uz, ui = self._parts(U, N)
        k = design.struts.stiffness_n_per_m[None] * (1 + self.strut_stiffness_rel_tol * uk)
        c = design.struts.damping_n_s_per_m[None] * (1 + self.strut_damping_rel_tol * uc)
        f0 = min(float(np.min(a.frequencies_hz)) for a in design.arrays) if design.arrays else 1.0
        z0 = float(design.arrays[0].damping_ratio[0]) if design.arrays else 0.0
        f = f0 * (1 + self.array_fundamental_rel_tol * uf)
        z = z0 * self.damping_factor(uz)
        lam, R = np.linalg.eigh(design.bus.inertia_kg_m2)
        scaled = lam[None] * (1 + self.bus_inertia_rel_tol * ui)
        inertia = np.einsum("ij,nj,kj->nik", R, scaled, R)
        gains = {}
        batch, _ = self._split_keys()
        if batch:
            factors = self._key_factors(U, N)
            for j in batch:
                name = self.design_keys[j][0]
                key = name.split(".", 1)[1]
                value = getattr(design.controller, key)
                if key == "derivative_filter_hz":
                    gains[key] = float(value) * factors[:, j]
                else:
                    gains[key] = np.asarray(value, float)[None] * factors[:, j, None]
        return BatchInputs(k, c, f, z, inertia, **gains)

    def scenario(self, design, k, c, f0, zeta, q, controller=None):
        """The effective strut, array, bus-inertia and controller quantities of a scenario, CasADi
        expressions (a scenario's other design keys are fixed in its model: :meth:`with_keys`).

        Parameters
        ----------
        design : Design
            The base design (its bus inertia's principal axes and values).
        k, c : casadi.MX, shape (N,)
        f0, zeta : casadi.MX or float
        q : casadi.MX, shape (d,)
            The scenario's normalised point (a solver parameter).
        controller : dict, optional
            The nominal ``"kp"``, ``"ki"``, ``"kd"`` (3 values each) and ``"filter_hz"`` where
            they are variables (:meth:`vipopt.optimize.CoDesignProblem.controller_values`).

        Returns
        -------
        k, c, f0, zeta, bus_inertia_delta, controller
            ``controller``: the scenario's gains and filter, as ``controller`` (only those that a
            design key or a variable moves).
        """
        import casadi as ca

        N = design.struts.count
        k_s = k * (1 + self.strut_stiffness_rel_tol * q[0:N])
        c_s = c * (1 + self.strut_damping_rel_tol * q[N:2 * N])
        f_s = f0 * (1 + self.array_fundamental_rel_tol * q[2 * N])
        z_s = zeta * self.damping_factor(q[2 * N + 1])
        lam, R = np.linalg.eigh(design.bus.inertia_kg_m2)
        R = ca.DM(R)
        delta = R @ ca.diag(ca.DM(lam) * self.bus_inertia_rel_tol * q[2 * N + 2:2 * N + 5]) @ R.T
        out = dict(controller or {})
        batch, _ = self._split_keys()
        for j in batch:
            name, tol = self.design_keys[j]
            slot, key = CONTROLLER_KEYS[name], name.split(".", 1)[1]
            factor = 1 + tol * q[2 * N + 5 + j]
            if slot == "filter_hz":
                out[slot] = out.get(slot, design.controller.derivative_filter_hz) * factor
            else:
                nominal = out.get(slot, list(np.asarray(getattr(design.controller, key), float)))
                out[slot] = [nominal[i] * factor for i in range(3)]
        return k_s, c_s, f_s, z_s, delta, out

    def describe(self):
        a, b = self.array_damping_factor_range
        keys = "".join(f", {name} +-{100 * t:g} %" for name, t in self.design_keys)
        return (f"strut stiffness +-{100 * self.strut_stiffness_rel_tol:g} % and damping "
                f"+-{100 * self.strut_damping_rel_tol:g} % per strut, array fundamental "
                f"+-{100 * self.array_fundamental_rel_tol:g} %, array damping x{a:g}-{b:g}, bus principal inertias "
                f"+-{100 * self.bus_inertia_rel_tol:g} %{keys}")


def _scaled(value, factor):
    """A design value (number or per-item array) times a factor."""
    if value is None:
        return None
    return float(value) * float(factor) if np.ndim(value) == 0 else np.asarray(value, float) * float(factor)


def _design_key_names():
    """Scalar ``section.key`` parameters a box may hold: those of sweeps, without the box's own
    quantities (struts' stiffness and damping, the arrays' frequencies and damping) and the
    requirement limits."""
    from .parameters import ALIASES, BATCH_KEYS, BATCH_PARAMETERS, SCALE_PARAMETERS, parameter_names

    own = set(BATCH_PARAMETERS) - set(BATCH_KEYS)
    # the series stiffness of three-parameter struts is not one of the box's own quantities
    series = "struts.series_stiffness_n_per_m"
    return tuple(n for n in parameter_names() if "." in n and (n not in ALIASES or n == series) and n not in own
                 and n not in SCALE_PARAMETERS and not n.startswith(("requirements.", "arrays.frequencies_hz")))


def _corners(active, rng, limit):
    idx = np.nonzero(active)[0]
    d = len(active)
    if 2 ** len(idx) <= limit:
        signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(idx)))) if len(idx) else np.zeros((1, 0))
    else:
        signs = rng.choice((-1.0, 1.0), size=(limit, len(idx)))
    out = np.zeros((len(signs), d))
    out[:, idx] = signs
    return out


def search_worst(fun, active, n_random=2000, corners=4096, seed=0, rounds=4, refine=2, refine_below=0.25):
    """Worst point of a box for each of several slack functions, by corners, random points and a
    coordinate pattern search.

    Parameters
    ----------
    fun : callable
        ``fun(U) -> S``: U (n, d) normalised points in [-1, 1]^d, S (n, r) slacks (smaller is
        worse; NaN counts as -inf).
    active : array of bool, shape (d,)
        The coordinates that move anything.
    n_random, corners : int
        Random interior points; corners searched (all of them when the box has at most this
        many).
    seed : int
    rounds : int
        Halvings of the pattern-search step (from 1).
    refine : int
        Starting points of the pattern search per slack: the worst ones found.
    refine_below : float
        Only slacks whose worst sampled value is below this are refined (a requirement far from
        its bound everywhere sampled keeps its sampled worst point).

    Returns
    -------
    points : ndarray, shape (r, d)
        The worst point found for each slack.
    slacks : ndarray, shape (r,)
    evaluations : int
    """
    rng = np.random.default_rng(seed)
    active = np.asarray(active, bool)
    d = len(active)
    U = np.vstack([np.zeros((1, d)), _corners(active, rng, corners),
                   rng.uniform(-1, 1, (n_random, d)) * active[None]])
    S = np.asarray(fun(U), float)
    S = np.where(np.isnan(S), -np.inf, S)
    evaluations = len(U)
    r = S.shape[1]
    order = np.argsort(S, axis=0)[:refine]                              # (refine, r)
    starts = U[order.T.ravel()]                                         # (r * refine, d)
    best = S[order.T.ravel(), np.repeat(np.arange(r), refine)]
    which = np.repeat(np.arange(r), refine)
    idx = np.nonzero(active)[0]
    final_points, final_best = starts.copy(), best.copy()
    near = np.repeat(S.min(axis=0) < refine_below, refine)
    starts, best, which = starts[near], best[near], which[near]
    step = 1.0
    for _ in range(rounds if len(starts) and len(idx) else 0):
        improved = True
        while improved:
            improved = False
            # every single-coordinate move of every start, evaluated together
            moves = np.repeat(starts, 2 * len(idx), axis=0)
            delta = np.zeros((2 * len(idx), d))
            delta[np.arange(len(idx)), idx] = step
            delta[len(idx) + np.arange(len(idx)), idx] = -step
            moves = np.clip(moves + np.tile(delta, (len(starts), 1)), -1.0, 1.0)
            Sm = np.asarray(fun(moves), float)
            Sm = np.where(np.isnan(Sm), -np.inf, Sm)
            evaluations += len(moves)
            vals = Sm[np.arange(len(moves)), np.repeat(which, 2 * len(idx))].reshape(len(starts), -1)
            k = np.argmin(vals, axis=1)
            better = vals[np.arange(len(starts)), k] < best
            if better.any():
                improved = True
                starts[better] = moves.reshape(len(starts), -1, d)[better, k[better]]
                best[better] = vals[better, k[better]]
        step /= 2.0
    final_points[near], final_best[near] = starts, best
    best = final_best.reshape(r, refine)
    starts = final_points.reshape(r, refine, d)
    j = np.argmin(best, axis=1)
    return starts[np.arange(r), j], best[np.arange(r), j], evaluations


@dataclass(frozen=True)
class WorstCase:
    """The worst case of each requirement over a box.

    Attributes
    ----------
    names : tuple of str
        Requirement names.
    values, slacks, relative_slacks : ndarray, shape (r,)
        At the worst point found.
    points : ndarray, shape (r, d)
        Normalised worst points.
    evaluations : int
    feasible_fraction : float
        Of the points checked, the fraction meeting every requirement (:func:`verify`; NaN for a
        search).
    """

    names: tuple
    values: np.ndarray
    slacks: np.ndarray
    relative_slacks: np.ndarray
    points: np.ndarray
    evaluations: int
    feasible_fraction: float = math.nan

    @property
    def feasible(self):
        """Every requirement met at its worst point."""
        return bool(np.all(self.slacks >= 0))                          # NaN compares False: fails

    def failing(self):
        """Names of the requirements whose worst case fails."""
        return [n for n, s in zip(self.names, self.slacks) if not s >= 0]

    def frame(self, box, design):
        """One row per requirement: the worst value, slack and where (the physical multipliers)."""
        import pandas as pd

        N = design.struts.count
        rows = []
        for n, v, s, rs, u in zip(self.names, self.values, self.slacks, self.relative_slacks, self.points):
            uk, uc, uf, uz, ui = box._parts(u, N)
            row = {"requirement": n, "worst_value": v, "worst_slack": s, "worst_relative_slack": rs,
                   "passed": bool(s >= 0)}
            row.update({f"strut_stiffness_factor_{i + 1}": 1 + box.strut_stiffness_rel_tol * x for i, x in enumerate(uk)})
            row.update({f"strut_damping_factor_{i + 1}": 1 + box.strut_damping_rel_tol * x for i, x in enumerate(uc)})
            row["array_fundamental_factor"] = 1 + box.array_fundamental_rel_tol * uf
            row["array_damping_factor"] = box.damping_factor(uz)
            row.update({f"bus_principal_inertia_factor_{i + 1}": 1 + box.bus_inertia_rel_tol * x for i, x in enumerate(ui)})
            if box.design_keys:
                row.update({f"{name}_factor": f for (name, _), f in zip(box.design_keys, box._key_factors(u, N)[0])})
            rows.append(row)
        return pd.DataFrame(rows)


def _relative_slacks(reqs, values):
    """Slack over |limit| of every requirement, (n, r) (the spectral abscissa, whose limit is 0,
    in 1/s); NaN stays NaN."""
    return np.column_stack([np.asarray(r.slack(values[r.name]), float) / (abs(r.limit) if r.limit != 0 else 1.0)
                            for r in reqs])


def _slack_function(design, box):
    """fun(U) -> relative slack of every requirement at the box's points, for :func:`search_worst`;
    with the requirement set."""
    from .requirements import requirement_set

    reqs = requirement_set(design.requirements)

    def fun(U):
        return _relative_slacks(reqs, box.evaluate(design, U)[0])

    return fun, reqs


def worst_case(design, box, n_random=2000, corners=4096, seed=0):
    """The worst case of every requirement of ``design`` over ``box`` (:func:`search_worst`)."""

    fun, reqs = _slack_function(design, box)
    points, rel, evaluations = search_worst(fun, box.active(design.struts.count), n_random, corners, seed)
    values = box.evaluate(design, points)[0]
    vals = np.array([values[r.name][i] for i, r in enumerate(reqs)])
    slacks = np.array([r.slack(v) for r, v in zip(reqs, vals)])
    return WorstCase(tuple(r.name for r in reqs), vals, slacks, rel, points, evaluations)


def verify(design, box, n_random=10_000, seed=1, corners=MAX_EXACT_CORNERS, extra_points=None):
    """Check a design at every corner of the box (or ``corners`` random ones when there are more),
    ``n_random`` random points and any ``extra_points``; the smallest slack of each requirement
    and where.

    Returns
    -------
    WorstCase
        Without pattern search: the worst of the points checked; ``feasible`` is the verdict.
    """
    from .requirements import requirement_set

    rng = np.random.default_rng(seed)
    active = box.active(design.struts.count)
    d = len(active)
    U = np.vstack([np.zeros((1, d)), _corners(active, rng, corners), rng.uniform(-1, 1, (n_random, d)) * active[None]]
                  + ([] if extra_points is None else [np.atleast_2d(np.asarray(extra_points, float))]))
    reqs = requirement_set(design.requirements)
    worst_idx = np.zeros(len(reqs), int)
    worst_rel = np.full(len(reqs), np.inf)
    passing = 0
    for start in range(0, len(U), 8192):
        chunk = U[start:start + 8192]
        values, feasible = box.evaluate(design, chunk)
        passing += int(feasible.sum())
        rel = _relative_slacks(reqs, values)
        rel = np.where(np.isnan(rel), -np.inf, rel)
        for j in range(len(reqs)):
            i = int(np.argmin(rel[:, j]))
            if rel[i, j] < worst_rel[j]:
                worst_rel[j], worst_idx[j] = rel[i, j], start + i
    points = U[worst_idx]
    values = box.evaluate(design, points)[0]
    vals = np.array([values[r.name][i] for i, r in enumerate(reqs)])
    slacks = np.array([r.slack(v) for r, v in zip(reqs, vals)])
    return WorstCase(tuple(r.name for r in reqs), vals, slacks, worst_rel, points, len(U), passing / len(U))
