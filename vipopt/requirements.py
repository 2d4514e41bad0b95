"""The requirement vocabulary, and the exact evaluation of the requirement set for one design.

Every requirement of vipopt is one entry of :data:`GROUPS` and nothing else: its name, its group,
its unit, its bound (one-sided, or two-sided), the limit field of
:class:`~vipopt.design.Requirements` that sets the bound, and from these its table columns, its
slack and its pass rule. The single-design path (:func:`evaluate`), the batched path
(:class:`vipopt.batch.BatchResult`), sweeps, boundaries, Monte Carlo, Pareto fronts, the
co-design objectives, the command line and the JSON output all take their names, columns,
slacks and verdicts from here. Adding a requirement is one entry in :data:`GROUPS` plus its
evaluation in :func:`evaluate` and in the batched path.

Column convention (unit suffix last): the value column is the name with its unit suffix
(``isolation_x``, ``torque_deviation_rz``, ``gain_margin_x_db``,
``closed_loop_spectral_abscissa_per_s``), the slack column is ``slack_`` plus the value column,
and the verdict column is ``pass_`` plus the name.

The slack is the distance to the bound that binds, positive when the requirement is met:
``upper - value`` for an upper bound, ``value - lower`` for a lower bound, the smaller of the two
for a two-sided requirement. An open (infinite) bound never binds, so an infinite gain margin
has an infinite slack, and a NaN value a NaN slack and a failed verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .analysis import corner_frequencies, isolation_peaks, modal_frequencies, torque_deviations
from .design import AXES
from .margins import AttitudeLoop
from .structure import build_model
from .statespace import FlexibleSystem

__all__ = ["Group", "Requirement", "GROUPS", "LIMIT_GROUPS", "group", "COLUMN_SUFFIXES", "requirement_set",
           "column_name", "slack", "passed", "requirement_columns", "group_worst", "rows_worst", "gain_margin_value", "loop_requirement_value", "LOOP_GROUPS", "table_values", "RequirementResult",
           "Evaluation", "evaluate"]

#: Column suffix of each unit (``"1"``: dimensionless).
COLUMN_SUFFIXES = {"1": "", "dB": "_db", "deg": "_deg", "Hz": "_hz", "1/s": "_per_s", "rad/s": "_rad_s", "rad": "_rad"}


def column_name(quantity, unit):
    """A table column: the quantity with its unit suffix last (``gain_margin_x`` -> ``gain_margin_x_db``)."""
    return quantity + COLUMN_SUFFIXES[unit]


@dataclass(frozen=True)
class Group:
    """A family of requirements that share a limit, a bound and a unit.

    Attributes
    ----------
    name : str
        ``"isolation"``, ``"torque"``, ``"gain_margin"``, ``"stability"``, ``"jitter"``.
    prefix : str
        Requirement names are ``prefix_member`` (or ``prefix`` alone without members).
    unit : str
        A key of :data:`COLUMN_SUFFIXES`.
    bound : {"upper", "lower"}
        Which side the limit bounds.
    limit : str or None
        The :class:`~vipopt.design.Requirements` field holding the limit; None for a fixed one.
    members : callable
        ``members(requirements) -> tuple of str``: directions or axes the group applies to.
    description : str
    worst_column : str
        Column of the group's binding value over its members: the largest for an upper bound
        (``isolation_max``), the smallest for a lower one (``gain_margin_min_db``).
    fixed_limit : float
        The limit when ``limit`` is None.
    strict : bool
        The value must stay strictly inside the bound (stability: abscissa < 0).
    """

    name: str
    prefix: str
    unit: str
    bound: str
    limit: str | None
    members: Callable
    description: str
    worst_column: str
    fixed_limit: float = 0.0
    strict: bool = False

    @property
    def pass_column(self):
        """Column of the verdict of every member together (``pass_gain_margin``)."""
        return "pass_" + self.name

    def limit_value(self, requirements):
        """The limit of this group in a requirement set."""
        return self.fixed_limit if self.limit is None else float(getattr(requirements, self.limit))


#: The requirement groups, in the order every table lists them.
GROUPS = (
    Group("isolation", "isolation", "1", "upper", "max_transmissibility",
          lambda req: tuple(req.isolation_directions),
          "peak |G_ii| in the isolation band (f >= isolation_band_min_hz)", "isolation_max"),
    Group("torque", "torque_deviation", "1", "upper", "max_torque_deviation",
          lambda req: ("rx", "ry", "rz"),
          "largest | |G_ii| - 1 | for rx, ry, rz in the torque band (0 <= f <= torque_band_max_hz)",
          "torque_deviation_max"),
    Group("gain_margin", "gain_margin", "dB", "lower", "min_gain_margin_db",
          lambda req: AXES,
          "attitude-loop gain margin per axis, loop at a time (-inf when the closed loop is unstable)",
          "gain_margin_min_db"),
    Group("phase_margin", "phase_margin", "deg", "lower", "min_phase_margin_deg",
          lambda req: AXES if req.min_phase_margin_deg is not None else (),
          "attitude-loop phase margin per axis, loop at a time (-inf when the closed loop is unstable); its at_hz "
          "is the gain crossover", "phase_margin_min_deg"),
    Group("bandwidth", "bandwidth", "Hz", "lower", "min_bandwidth_hz",
          lambda req: AXES if req.min_bandwidth_hz is not None else (),
          "attitude-loop bandwidth per axis, where |L / (1 + L)| first falls to 1/sqrt(2), loop at a time "
          "(-inf when the closed loop is unstable)", "bandwidth_min_hz"),
    Group("stability", "closed_loop_spectral_abscissa", "1/s", "upper", None,
          lambda req: ("",),
          "largest real part of the closed-loop eigenvalues, all axes closed (stable when < 0)",
          "closed_loop_spectral_abscissa_per_s", fixed_limit=0.0, strict=True),
    Group("jitter", "jitter", "rad/s", "upper", "max_jitter_rad_s",
          lambda req: AXES if req.max_jitter_rad_s is not None else (),
          "largest bus attitude-rate amplitude per axis over the rotor speed range, rotor phases worst "
          "(inf when the closed loop is unstable); its at_hz is the rotor speed (rev/s) where it is set",
          "jitter_max_rad_s"),
    Group("jitter_los", "jitter_los", "rad", "upper", "max_line_of_sight_jitter_rad",
          lambda req: (tuple(str(i + 1) for i in range(len(req.line_of_sight_sensitivity)))
                       if req.max_line_of_sight_jitter_rad is not None else ()),
          "largest amplitude of each line of sight S theta_b over the rotor speed range, rotor phases worst "
          "(inf when the closed loop is unstable); its at_hz is the rotor speed (rev/s)", "jitter_los_max_rad"),
)
_GROUPS_BY_NAME = {g.name: g for g in GROUPS}

#: Requirement limit field -> its group (the limits an epsilon-constraint front can move).
LIMIT_GROUPS = {g.limit: g for g in GROUPS if g.limit is not None}


def group(name):
    """The :class:`Group` called ``name``."""
    return _GROUPS_BY_NAME[name]


@dataclass(frozen=True)
class Requirement:
    """One requirement: ``lower <= value <= upper`` (``value < upper`` when strict).

    Attributes
    ----------
    name : str
        For example ``"isolation_rz"``.
    group : str
    member : str
        The direction or axis (``"rz"``, ``"x"``), or ``""``.
    unit : str
    lower, upper : float
        The bounds; -inf or inf where open.
    strict : bool
    """

    name: str
    group: str
    member: str
    unit: str
    lower: float
    upper: float
    strict: bool = False

    @property
    def limit(self):
        """The finite bound the group's limit sets (every requirement is one-sided)."""
        return self.upper if math.isfinite(self.upper) else self.lower

    @property
    def column(self):
        """Value column, unit suffix last (``gain_margin_x_db``)."""
        return column_name(self.name, self.unit)

    @property
    def slack_column(self):
        return "slack_" + self.column

    @property
    def at_column(self):
        """Column of the frequency at which the value is set (``gain_margin_x_at_hz``); None for
        the spectral abscissa, which no frequency sets."""
        return None if self.group == "stability" else f"{self.name}_at_hz"

    @property
    def pass_column(self):
        return "pass_" + self.name

    def slack(self, value):
        """Distance to the binding bound (see :func:`slack`)."""
        return slack(value, self.lower, self.upper)

    def passed(self, value):
        """Verdict (see :func:`passed`)."""
        return passed(value, self.lower, self.upper, self.strict)


def requirement_set(requirements):
    """Every requirement of a requirement set, in table order.

    Parameters
    ----------
    requirements : Requirements

    Returns
    -------
    tuple of Requirement
    """
    out = []
    for g in GROUPS:
        members = g.members(requirements)
        if not members:
            continue
        limit = g.limit_value(requirements)
        lower, upper = (-math.inf, limit) if g.bound == "upper" else (limit, math.inf)
        for member in members:
            name = f"{g.prefix}_{member}" if member else g.prefix
            out.append(Requirement(name, g.name, member, g.unit, lower, upper, g.strict))
    return tuple(out)


def slack(value, lower, upper):
    """Distance to the bound that binds; positive when met, NaN for a NaN value.

    An open (infinite) bound never binds, even for an infinite value. Works on scalars and
    arrays.
    """
    v = np.asarray(value, float)
    with np.errstate(invalid="ignore"):
        below = v - lower if math.isfinite(lower) else np.full(v.shape, np.inf)
        above = upper - v if math.isfinite(upper) else np.full(v.shape, np.inf)
        out = np.where(np.isnan(v), np.nan, np.minimum(below, above))
    return float(out) if out.ndim == 0 else out


def passed(value, lower, upper, strict=False):
    """Whether ``lower <= value <= upper`` (``value < upper`` when strict); False for NaN."""
    v = np.asarray(value, float)
    with np.errstate(invalid="ignore"):
        ok = (lower <= v) & ((v < upper) if strict else (v <= upper))
    return bool(ok) if ok.ndim == 0 else ok


def requirement_columns(requirements, values):
    """Value, slack and verdict columns of every requirement, and ``feasible``.

    Parameters
    ----------
    requirements : Requirements
    values : dict
        Requirement name to its values (array, one per design or point); a requirement's
        ``at_column`` to the frequencies where they are set, optionally (Hz, NaN where none).

    Returns
    -------
    dict
        Column name to array, in table order.
    """
    cols = {}
    feasible = None
    for r in requirement_set(requirements):
        v = np.asarray(values[r.name], float)
        ok = np.asarray(r.passed(v), bool)
        cols[r.column] = v
        cols[r.slack_column] = np.asarray(r.slack(v), float)
        cols[r.pass_column] = ok
        if r.at_column is not None and r.at_column in values:
            cols[r.at_column] = np.asarray(values[r.at_column], float)
        feasible = ok if feasible is None else feasible & ok
    cols["feasible"] = feasible
    return cols


def group_worst(requirements, values, group_name):
    """The binding value of a group over its members, one per design or point: the largest for
    an upper bound, the smallest for a lower one (NaN when any member is NaN).

    Parameters
    ----------
    requirements : Requirements
    values : dict
        Requirement name to its values (scalar or array).
    group_name : str

    Returns
    -------
    ndarray, shape (n,)
    """
    stack = np.column_stack([np.atleast_1d(np.asarray(values[r.name], float))
                             for r in requirement_set(requirements) if r.group == group_name])
    return _worst(group_name, stack)


def rows_worst(results, group_name):
    """The binding value of a group over the RequirementResult rows of one design."""
    return float(_worst(group_name, np.array([[r.value for r in results if r.group == group_name]]))[0])


def loop_requirement_value(value, closed_loop_stable):
    """The value of a loop requirement (gain margin, phase margin, bandwidth): the margin, or
    -inf where the closed loop is unstable (an unstable loop has no margin to speak of). Scalars
    or arrays."""
    return np.where(closed_loop_stable, value, -math.inf)


#: The gain margin's value (:func:`loop_requirement_value`).
gain_margin_value = loop_requirement_value

#: Loop requirement group -> (AxisMargins field, field of the frequency that sets it).
LOOP_GROUPS = {"gain_margin": ("gain_margin_db", "phase_crossover_hz"),
               "phase_margin": ("phase_margin_deg", "gain_crossover_hz"),
               "bandwidth": ("bandwidth_hz", "bandwidth_hz")}


def _worst(group_name, stack):
    """The binding value of each row of ``stack`` (n, members) of a group's values."""
    with np.errstate(invalid="ignore"):
        out = stack.max(axis=1) if _GROUPS_BY_NAME[group_name].bound == "upper" else stack.min(axis=1)
    return np.where(np.any(np.isnan(stack), axis=1), np.nan, out)


def table_values(requirements, table):
    """Requirement name to its values, from a table with the vocabulary's value columns."""
    return {r.name: np.asarray(table[r.column], float) for r in requirement_set(requirements)}


@dataclass(frozen=True)
class RequirementResult:
    """One requirement's exact value for one design.

    Attributes
    ----------
    requirement : Requirement
    value : float
    freq_hz : float
        Frequency at which the value is attained, where that applies (Hz); NaN otherwise.
    """

    requirement: Requirement
    value: float
    freq_hz: float = math.nan

    name = property(lambda self: self.requirement.name)
    group = property(lambda self: self.requirement.group)
    unit = property(lambda self: self.requirement.unit)
    lower = property(lambda self: self.requirement.lower)
    upper = property(lambda self: self.requirement.upper)
    column = property(lambda self: self.requirement.column)

    @property
    def slack(self):
        """Distance to the binding bound; negative when violated, NaN when the value is NaN."""
        return self.requirement.slack(self.value)

    @property
    def passed(self):
        """Whether the requirement holds."""
        return self.requirement.passed(self.value)

    @property
    def relative_slack(self):
        """Slack over the size of the limit; a zero limit (the spectral abscissa) gives +-inf by
        the verdict, NaN stays NaN."""
        slack, limit = self.slack, abs(self.requirement.limit)
        if math.isnan(slack) or limit > 0:
            return slack / limit if limit > 0 else slack
        return math.inf if self.passed else -math.inf

    def __repr__(self):
        return (f"RequirementResult({self.name}={self.value:.6g}{'' if self.unit == '1' else ' ' + self.unit}, "
                f"slack={self.slack:.4g}, {'pass' if self.passed else 'FAIL'})")

    def to_json_dict(self):
        """name, group, unit, value, bounds, slack, verdict and frequency; infinities as None."""
        return {"name": self.name, "group": self.group, "unit": self.unit, "value": _num(self.value),
                "lower": _num(self.lower), "upper": _num(self.upper), "slack": _num(self.slack),
                "passed": self.passed, "at_hz": _num(self.freq_hz)}


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class Evaluation:
    """Everything vipopt computes for one design.

    Attributes
    ----------
    natural_frequencies_hz, damping_ratios : ndarray
        Coupled flexible modes.
    corner_frequencies : dict
        Direction to :class:`~vipopt.analysis.CornerFrequency` (arrays rigid).
    isolation_peaks : dict
        Direction to :class:`~vipopt.analysis.IsolationPeak`.
    torque_deviations : dict
        rx, ry, rz to :class:`~vipopt.analysis.TorqueDeviation`.
    margins : dict
        x, y, z to :class:`~vipopt.margins.AxisMargins` (loop-at-a-time).
    closed_loop_stable : bool
        All three axes closed.
    loop_model : str
        ``"coupled"`` or ``"cascade"``.
    requirements : tuple of RequirementResult
        In the order of :func:`requirement_set`.
    diagnoses : tuple of str
        Findings an engineer needs beside the numbers (:func:`diagnose`): a requirement set at
        0 Hz by the masses and inertias, the unstable axis and pole, a slow closed-loop pole.
    """

    natural_frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    corner_frequencies: dict
    isolation_peaks: dict
    torque_deviations: dict
    margins: dict
    closed_loop_stable: bool
    loop_model: str
    requirements: tuple
    extras: dict = field(default_factory=dict)
    diagnoses: tuple = ()

    @property
    def feasible(self):
        """True when every requirement passes."""
        return all(r.passed for r in self.requirements)

    @property
    def limiting_requirement(self):
        """Name of the requirement with the smallest slack relative to its limit (the one that
        binds first, or fails worst); None when every value is NaN."""
        return limiting_requirement(self.requirements)

    def values(self):
        """Requirement name to its value."""
        return {r.name: r.value for r in self.requirements}

    def frequencies(self):
        """Requirement ``at_column`` to the frequency at which its value is set (Hz; NaN if none)."""
        return {r.requirement.at_column: r.freq_hz for r in self.requirements if r.requirement.at_column}

    def group_worst(self, group_name):
        """The binding value of a group (see :func:`group_worst`)."""
        return rows_worst(self.requirements, group_name)

    def frame(self):
        """One row in the columns of :meth:`vipopt.batch.BatchResult.frame`: every requirement's
        value, slack and verdict, ``feasible``, then the margins that are not requirements."""
        import pandas as pd

        cols = {}
        for r in self.requirements:
            cols[r.column] = [r.value]
            cols[r.requirement.slack_column] = [r.slack]
            cols[r.requirement.pass_column] = [r.passed]
            if r.requirement.at_column is not None:
                cols[r.requirement.at_column] = [r.freq_hz]
        cols["feasible"] = [self.feasible]
        for axis, m in self.margins.items():
            cols.update({k: [v] for k, v in margin_columns(axis, m).items() if k not in cols})
        return pd.DataFrame(cols)

    def __repr__(self):
        failing = [r.name for r in self.requirements if not r.passed]
        return (f"Evaluation(feasible={self.feasible}, loop_model={self.loop_model!r}, "
                f"{len(self.natural_frequencies_hz)} modes, failing={failing})")

    def to_json_dict(self):
        """A JSON-ready mapping (infinite values become None)."""
        out = {
            "natural_frequencies_hz": [_num(f) for f in self.natural_frequencies_hz],
            "damping_ratios": [_num(z) for z in self.damping_ratios],
            "corner_frequency_hz": {k: _num(v.freq_hz) for k, v in self.corner_frequencies.items()},
            "isolation_peak": {k: _num(v.transmissibility) for k, v in self.isolation_peaks.items()},
            "torque_deviation": {k: _num(v.deviation) for k, v in self.torque_deviations.items()},
            "margins": {k: v.to_json_dict() for k, v in self.margins.items()},
            "closed_loop_stable": bool(self.closed_loop_stable),
            "loop_model": self.loop_model,
            "requirements": [r.to_json_dict() for r in self.requirements],
            "feasible": self.feasible,
            "limiting_requirement": self.limiting_requirement,
            "diagnoses": list(self.diagnoses),
        }
        out.update(self.extras)
        return out


def margin_columns(axis, margins):
    """Columns of the margins of one axis that are not requirements (unit suffix last)."""
    return {column_name(f"phase_margin_{axis}", "deg"): margins.phase_margin_deg,
            column_name(f"gain_crossover_{axis}", "Hz"): margins.gain_crossover_hz,
            column_name(f"phase_crossover_{axis}", "Hz"): margins.phase_crossover_hz,
            column_name(f"bandwidth_{axis}", "Hz"): margins.bandwidth_hz}


def evaluate(design, model=None, loop_model=None):
    """Evaluate the frequency-domain analyses and the requirement set of a design.

    Parameters
    ----------
    design : Design
    model : StructuralModel, optional
        Pre-built model of ``design``.
    loop_model : {"coupled", "cascade"}, optional
        Attitude-loop plant; defaults to ``design.controller.loop_model``.

    Returns
    -------
    Evaluation
    """
    model = build_model(design) if model is None else model
    req = design.requirements
    freq_hz, zeta = modal_frequencies(model)
    corners = corner_frequencies(design)
    system = FlexibleSystem(model)   # one set of factorisations (and, for a large model, one modal form)
    iso_all = isolation_peaks(model, req.isolation_band_min_hz, system=system)
    torque = torque_deviations(model, req.torque_band_max_hz, system=system)
    loop = AttitudeLoop(design, model, loop_model, system=system)
    margins = loop.all_margins()
    abscissa = loop.spectral_abscissa()
    jitter = None
    extras = {}
    if design.disturbance is not None:
        from .jitter import broadband_rms, jitter_transfer, speed_averaged_rms, worst_over_speed

        transfer = jitter_transfer(design, "vip", model)
        jitter = worst_over_speed(transfer)
        extras["jitter_speed_averaged_rms"] = {a: _num(v) for a, v in speed_averaged_rms(transfer).items()}
        broadband = broadband_rms(transfer)
        if broadband is not None:
            extras["jitter_broadband"] = {k: ({n: _num(x) for n, x in v.items()} if isinstance(v, dict) else v)
                                          for k, v in broadband.items()}
        extras["jitter_worst_over_speed"] = {
            a: {"value": _num(w.value), "proven_bound": _num(w.bound), "unit": "rad" if a.startswith("los") else "rad/s",
                "rotor_speed_rpm": _num(w.speed_rpm)} for a, w in jitter.items()}
    results = []
    for r in requirement_set(req):
        if r.group == "isolation":
            value, at = iso_all[r.member].transmissibility, iso_all[r.member].freq_hz
        elif r.group == "torque":
            value, at = torque[r.member].deviation, torque[r.member].freq_hz
        elif r.group in LOOP_GROUPS:
            m = margins[r.member]
            field_value, field_at = LOOP_GROUPS[r.group]
            value, at = float(loop_requirement_value(getattr(m, field_value), abscissa < 0)), getattr(m, field_at)
        elif r.group in ("jitter", "jitter_los"):
            w = jitter[r.member if r.group == "jitter" else f"los_{r.member}"]
            value, at = w.value, w.speed_rad_s / (2.0 * math.pi)
        else:
            value, at = abscissa, math.nan
        results.append(RequirementResult(r, float(value), float(at)))
    results = tuple(results)
    return Evaluation(freq_hz, zeta, corners, iso_all, torque, margins, abscissa < 0, loop.loop_model,
                      results, extras, diagnoses=diagnose(design, model, loop, results))


def limiting_requirement(results):
    """Name of the result with the smallest slack relative to its limit; None when all are NaN.

    Parameters
    ----------
    results : sequence of RequirementResult
    """
    rows = [r for r in results if not math.isnan(r.relative_slack)]
    return min(rows, key=lambda r: r.relative_slack).name if rows else None


#: A stable closed loop whose slowest pole decays slower than this (1/s) is remarked on.
SLOW_POLE_PER_S = 1e-3


def diagnose(design, model, loop, results):
    """What the numbers alone do not tell (one sentence each).

    - A torque requirement that fails, or binds first, at 0 Hz: there the control torque splits
      between payload and bus by their rigid-body inertias about the common mass centre (the
      rigid-body limit of Eq. 14), which no strut or array frequency or damping moves.
    - An unstable closed loop: the axis whose attitude the unstable pole moves most, the pole,
      and whether the gains are the paper's defaults (tuned for the paper's 1364/1164/1255 kg m^2
      bus, Sect. 3.2).
    - A stable closed loop with a pole slower than :data:`SLOW_POLE_PER_S`: its time constant.

    Parameters
    ----------
    design : Design
    model : StructuralModel
    loop : AttitudeLoop
    results : sequence of RequirementResult

    Returns
    -------
    tuple of str
    """
    from .design import Controller

    out = []
    limiting = limiting_requirement(results)
    G0 = None
    for r in results:
        if r.group == "torque" and (not r.passed or r.name == limiting):
            if G0 is None:
                from .statespace import frequency_response

                G0 = frequency_response(model, [0.0])[0]  # the rigid-body limit
            i_dir = ("x", "y", "z", "rx", "ry", "rz").index(r.requirement.member)
            if not abs(abs(abs(G0[i_dir, i_dir]) - 1.0) - r.value) <= 1e-6 * max(r.value, 1e-12):
                continue  # set by a mode in the band, which the design variables move
            axis = "xyz"[("rx", "ry", "rz").index(r.requirement.member)]
            i = "xyz".index(axis)
            p, b = design.payload, design.bus
            out.append(f"{r.name} = {r.value:.4g} is set at 0 Hz, the rigid-body limit, where the control torque "
                       f"divides between payload and bus by their masses and inertias about the common mass centre "
                       f"(payload {p.mass_kg:g} kg, I_{axis}{axis} {p.inertia_kg_m2[i, i]:g} kg m^2; bus "
                       f"{b.mass_kg:g} kg, I_{axis}{axis} {b.inertia_kg_m2[i, i]:g} kg m^2; and the arrays' masses): "
                       "no strut, array frequency or array damping setting moves it")
    a = loop.spectral_abscissa()
    if a >= 0:
        A = loop.closed_loop_matrix()
        w, V = np.linalg.eig(A)
        sampled = loop.law.sampled
        k = int(np.argmax(np.abs(w) if sampled else w.real))
        n = loop.A_plant.shape[0]
        axis = AXES[int(np.argmax(np.abs(loop.C_theta @ V[:n, k])))]
        c = design.controller
        paper = Controller()
        same = all(np.array_equal(getattr(c, f), getattr(paper, f)) for f in
                   ("proportional_gain_n_m_per_rad", "integral_gain_n_m_per_rad_s", "derivative_gain_n_m_s_per_rad"))
        pole = (f"pole z = {w[k].real:.4g}{w[k].imag:+.4g}j (|z| = {abs(w[k]):.6g}, sampled at "
                f"{loop.law.period_s:g} s)" if sampled else f"pole {w[k].real:.4g}{w[k].imag:+.4g}j 1/s")
        out.append(f"the closed loop is unstable: {pole}, mostly in the {axis} "
                   "attitude" + ("; the controller gains are the paper's defaults, tuned for its bus (Sect. 3.2): "
                                 "set [controller] for this design" if same else ""))
    elif a > -SLOW_POLE_PER_S:
        out.append(f"the closed loop is stable, but its slowest pole ({a:.3g} 1/s) decays with a time constant of "
                   f"{-1 / a / 3600:.2g} h")
    return tuple(out)
