"""Modal truncation of the arrays' modes, chosen per band, and its check on the full model.

An FE array brings hundreds of modes, and every exact analysis grows with the cube of the
model. Most of those modes lie far above the frequencies at which the requirements are decided.
:func:`reduce_design` keeps, for each array (``[reduction]``, :class:`vipopt.design.ModalReduction`):

- every mode below ``cutoff_factor * band_max_hz``;
- every mode above it whose effective mass or inertia is at least ``min_participation`` of the
  array's (:func:`vipopt.arrays.modal_participation`);
- the array's lowest mode, so that ``array_fundamental_hz`` means the same on both models;

and returns a :class:`~vipopt.design.Design` with fewer modes per array (explicit P_f and H_f,
the kept columns of the full model's), so every evaluation path (single, batched, CasADi) runs
on it unchanged.

Why dropping modal coordinates is exact at zero frequency (docs/model.md, "Modal truncation of
the arrays"; derived here): array j enters Eq. 11 as M_2 = [[M_bb, L], [L^T, E]] with
L = [P_b; H_b] (6 x m) and the modal rows q'' + C_f q' + K_f q = -L^T b''. No force acts on the
arrays, so at frequency w the modes follow the bus, q_k = w^2 L_k^T b / D_k with
D_k = w_k^2 - w^2 + 2 j zeta_k w_k w, and the bus sees the apparent mass

    M_app(w) = M_bb + sum_k L_k L_k^T w^2 / D_k,

M_bb holding the whole array as rigid (hybrid coordinates). Dropping mode k removes exactly the
term L_k L_k^T w^2 / D_k (:func:`apparent_mass_change`): nothing at w = 0, about
L_k L_k^T (w / w_k)^2 well below w_k.

The reduced model's results are never trusted on their own: :func:`requirement_errors` compares
a reduced evaluation with the full model's, requirement by requirement, and the study runner
(:mod:`vipopt.studies.verify`) re-checks each study's reported result so.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .arrays import body_frame_coupling, modal_participation
from .design import ModalReduction
from .errors import DesignError

__all__ = ["band_max_hz", "select_modes", "truncate_arrays", "ReducedDesign", "reduce_design", "lift_design",
           "apparent_mass_change", "requirement_errors", "table_errors"]

TWO_PI = 2.0 * math.pi


def band_max_hz(design, spec=None):
    """The highest frequency at which the requirements are decided (Hz), and what sets it.

    Parameters
    ----------
    design : Design
    spec : ModalReduction, optional
        Defaults to ``design.reduction`` (or the defaults).

    Returns
    -------
    (float, str)
        ``[reduction] band_max_hz`` when given; otherwise the largest of the torque band's top
        (``requirements.torque_band_max_hz``), the isolator's highest suspension frequency with
        the arrays rigid (the gain-margin phase crossovers of the rocking and twisting modes lie
        at or below it) and, with a jitter requirement, the rotor harmonics' top frequency.
    """
    spec = _spec(design, spec)
    if spec.band_max_hz is not None:
        return float(spec.band_max_hz), "[reduction] band_max_hz"
    from .analysis import undamped_modes
    from .structure import build_model

    req = design.requirements
    parts = {"torque band top": float(req.torque_band_max_hz)}
    f_rigid, _ = undamped_modes(build_model(design.without_array_flexibility()))
    parts["highest suspension mode (arrays rigid)"] = float(np.max(f_rigid))
    if design.disturbance is not None and (req.max_jitter_rad_s is not None
                                           or req.max_line_of_sight_jitter_rad is not None):
        from .disturbance import harmonic_sources

        src = harmonic_sources(design)
        if src is not None and len(src.harmonics):
            parts["top rotor harmonic"] = float(np.max(src.harmonics) * design.disturbance.speed_range_rpm[1] / 60.0)
    name = max(parts, key=parts.get)
    return parts[name], name


def _spec(design, spec):
    spec = design.reduction if spec is None else spec
    return ModalReduction() if spec is None else spec


def select_modes(design, spec=None):
    """The modes each array keeps (ascending indices), the cutoff and the band edge.

    Parameters
    ----------
    design : Design
    spec : ModalReduction, optional
        Defaults to ``design.reduction``.

    Returns
    -------
    kept : tuple of ndarray of int
        One index array per array.
    cutoff_hz : float
        ``cutoff_factor * band_max_hz``.
    band : (float, str)
        :func:`band_max_hz`.
    """
    spec = _spec(design, spec)
    band = band_max_hz(design, spec)
    cutoff = spec.cutoff_factor * band[0]
    kept = []
    for a in design.arrays:
        f = np.asarray(a.frequencies_hz, float)
        score = modal_participation(a, design.bus.mass_centre_offset_m).score
        keep = (f < cutoff) | (score >= spec.min_participation)
        if len(f):
            keep[int(np.argmin(f))] = True
        kept.append(np.flatnonzero(keep))
    return tuple(kept), cutoff, band


def truncate_arrays(design, kept):
    """A copy of ``design`` whose arrays keep only the given modes.

    Each array becomes one with explicit P_f and H_f (the kept columns of the full model's, so
    its mass-matrix blocks are the full model's rows and columns bit for bit), the kept
    frequencies and damping ratios; mass, position and rotation stay. ``reduction`` is cleared.

    Parameters
    ----------
    design : Design
    kept : sequence of array_like of int
        Mode indices per array (at least one each).
    """
    from .arrays import array_modal_matrices

    if len(kept) != len(design.arrays):
        raise ValueError(f"kept: expected one index list per array ({len(design.arrays)}), found {len(kept)}")
    arrays = []
    for a, k in zip(design.arrays, kept):
        k = np.asarray(k, int)
        if k.size == 0:
            raise ValueError("kept: expected at least one mode per array, found none")
        P, H = array_modal_matrices(a)
        arrays.append(dataclasses.replace(
            a, frequencies_hz=np.asarray(a.frequencies_hz, float)[k].copy(),
            damping_ratio=np.asarray(a.damping_ratio, float)[k].copy(), mode_kinds=None, fe_modes=None,
            modal_momentum_sqrt_kg=P[:, k].copy(), modal_angular_momentum_sqrt_kg_m=H[:, k].copy()))
    return dataclasses.replace(design, arrays=tuple(arrays), reduction=None)


def apparent_mass_change(design, kept, freq_hz, damped=True):
    """Change of the bus's apparent mass when the arrays drop the modes not kept.

    Parameters
    ----------
    design : Design
        The full design.
    kept : sequence of array_like of int
    freq_hz : float
        Frequency (Hz).
    damped : bool
        With the modal damping (the exact change) or without (the estimate
        L_k L_k^T w^2 / (w_k^2 - w^2)).

    Returns
    -------
    ndarray, shape (6, 6), complex
        sum over the dropped modes of L_k L_k^T w^2 / D_k, about o_b in body axes: what the
        full model's bus has beyond the reduced model's (kg; kg m for the coupling; kg m^2).

    Notes
    -----
    Derived here (module docstring): with M_2 = [[M_bb, L], [L^T, E]] of Eq. 11 the arrays'
    modes, driven only through the bus, add L_k L_k^T w^2 / D_k to the bus's mass.
    """
    w = TWO_PI * float(freq_hz)
    out = np.zeros((6, 6), complex)
    for a, k in zip(design.arrays, kept):
        drop = np.setdiff1d(np.arange(a.mode_count), np.asarray(k, int))
        if drop.size == 0:
            continue
        Pb, Hb = body_frame_coupling(a)
        L = np.vstack([Pb, Hb])[:, drop]
        wk = TWO_PI * np.asarray(a.frequencies_hz, float)[drop]
        zeta = np.asarray(a.damping_ratio, float)[drop] if damped else np.zeros(drop.size)
        D = wk ** 2 - w ** 2 + 2j * zeta * wk * w
        out += (L * (w ** 2 / D)) @ L.T
    return out


@dataclass(frozen=True)
class ReducedDesign:
    """A design and its modally truncated copy.

    Attributes
    ----------
    full : Design
        The design as given (``reduction`` set).
    design : Design
        The reduced design (``reduction`` None); ``full`` itself when nothing is dropped.
    kept : tuple of ndarray of int
        Kept mode indices of each array of ``full``.
    cutoff_hz : float
    band_max_hz : float
    band_source : str
        What set ``band_max_hz`` (:func:`band_max_hz`).
    spec : ModalReduction
    """

    full: object
    design: object
    kept: tuple
    cutoff_hz: float
    band_max_hz: float
    band_source: str
    spec: ModalReduction

    @property
    def dropped(self):
        """Number of modes dropped from each array."""
        return tuple(a.mode_count - len(k) for a, k in zip(self.full.arrays, self.kept))

    def estimated_error(self):
        """The undamped apparent-mass change at ``band_max_hz``, diagonal, over the bus's rigid mass.

        Returns
        -------
        dict
            ``apparent_mass_change`` (kg in x, y, z; kg m^2 about rx, ry, rz through o_b) and
            ``relative`` (over the diagonal of M_bb, the bus with the arrays rigid).
        """
        from .structure import build_model

        dM = np.real(np.diag(apparent_mass_change(self.full, self.kept, self.band_max_hz, damped=False)))
        Mbb = np.diag(build_model(self.full.without_array_flexibility()).M)[6:12]
        names = ("x", "y", "z", "rx", "ry", "rz")
        return {"at_hz": self.band_max_hz, "apparent_mass_change": dict(zip(names, dM.tolist())),
                "relative": dict(zip(names, (np.abs(dM) / Mbb).tolist()))}

    def to_json_dict(self):
        """What was kept and why: a JSON-ready mapping for run.json."""
        spec = self.spec
        return {
            "band_max_hz": self.band_max_hz, "band_max_source": self.band_source, "cutoff_hz": self.cutoff_hz,
            "cutoff_factor": spec.cutoff_factor, "min_participation": spec.min_participation,
            "arrays": [{"modes": a.mode_count, "kept": len(k), "kept_modes": (k + 1).tolist(),
                        "top_kept_hz": float(np.max(np.asarray(a.frequencies_hz)[k])) if len(k) else None}
                       for a, k in zip(self.full.arrays, self.kept)],
            "modes_full": sum(a.mode_count for a in self.full.arrays),
            "modes_reduced": sum(len(k) for k in self.kept),
            "estimated_error_at_band_max": self.estimated_error(),
        }


def reduce_design(design, spec=None):
    """The modally truncated copy of a design (see the module docstring for the rule).

    Parameters
    ----------
    design : Design
    spec : ModalReduction, optional
        Defaults to ``design.reduction`` (or the defaults when the design has none).

    Returns
    -------
    ReducedDesign
    """
    spec = _spec(design, spec)
    kept, cutoff, (band, source) = select_modes(design, spec)
    if all(len(k) == a.mode_count for a, k in zip(design.arrays, kept)):
        reduced = dataclasses.replace(design, reduction=None)
    else:
        reduced = truncate_arrays(design, kept)
    return ReducedDesign(design, reduced, kept, float(cutoff), float(band), source, spec)


def lift_design(reduced, point):
    """The full-model design that a point of the reduced model stands for.

    A study varies a reduced design (struts, controller, the arrays' fundamental and damping,
    ...); this carries the change back: every section but the arrays comes from ``point``; each
    array's modes are the full model's, scaled by the factor its kept modes were scaled by, with
    the kept modes' damping ratios and, where the point changed them to one value for the array,
    that value for the dropped modes too (unchanged damping leaves the dropped modes' own).

    Parameters
    ----------
    reduced : ReducedDesign
    point : Design
        A design derived from ``reduced.design``.

    Returns
    -------
    Design
        With ``reduction`` None.
    """
    full = reduced.full
    if len(point.arrays) != len(full.arrays):
        raise DesignError(f"expected {len(full.arrays)} arrays (the full model's), found {len(point.arrays)}",
                          None, "[arrays]")
    arrays = []
    for a, p, k in zip(full.arrays, point.arrays, reduced.kept):
        f_full = np.asarray(a.frequencies_hz, float)
        f_point = np.asarray(p.frequencies_hz, float)
        if len(f_point) != len(k):
            raise DesignError(f"expected {len(k)} modes (the reduced model's), found {len(f_point)}", None,
                              "[arrays] frequencies_hz")
        scale = float(f_point.min() / f_full[k].min())
        z_point = np.asarray(p.damping_ratio, float)
        z = np.asarray(a.damping_ratio, float).copy()
        changed = not np.array_equal(z_point, z[k])
        if changed and np.all(z_point == z_point[0]):  # one new ratio for the array: every mode takes it
            z[:] = z_point[0]
        z[k] = z_point
        f = f_full if scale == 1.0 else f_full * scale
        if np.array_equal(z, a.damping_ratio) and scale == 1.0:
            arrays.append(a)
        else:
            arrays.append(dataclasses.replace(a, frequencies_hz=f, damping_ratio=z))
    return dataclasses.replace(point, arrays=tuple(arrays), reduction=None)


def _pair_error(reduced, full):
    """Absolute and relative error of one value; equal infinities are exact, NaN stays NaN."""
    if reduced == full:
        return 0.0, 0.0
    if not (math.isfinite(reduced) and math.isfinite(full)):
        return math.inf if not (math.isnan(reduced) or math.isnan(full)) else math.nan, math.nan
    err = abs(reduced - full)
    return err, err / abs(full) if full != 0 else math.inf


def _summary(rows, reduced_ok, full_ok):
    finite = [r for r in rows if r["relative_error"] is not None and math.isfinite(r["relative_error"])]
    worst = max(finite, key=lambda r: r["relative_error"]) if finite else None
    changed = [r["requirement"] for r in rows if r["reduced_pass"] != r["full_pass"]]
    return {"reduced_feasible": bool(reduced_ok), "full_feasible": bool(full_ok),
            "verdict_agrees": bool(reduced_ok) == bool(full_ok), "requirements_with_changed_verdict": changed,
            "max_relative_error": None if worst is None else worst["relative_error"],
            "max_relative_error_requirement": None if worst is None else worst["requirement"],
            "requirements": rows}


def _row(name, unit, vr, vf, pr, pf):
    err, rel = _pair_error(float(vr), float(vf))

    def num(v):
        return float(v) if math.isfinite(v) else None

    return {"requirement": name, "unit": unit, "reduced": num(float(vr)), "full": num(float(vf)),
            "absolute_error": num(err), "relative_error": num(rel), "reduced_pass": bool(pr), "full_pass": bool(pf)}


def requirement_errors(reduced_evaluation, full_evaluation):
    """Each requirement's value on the reduced and the full model, and the error.

    Parameters
    ----------
    reduced_evaluation, full_evaluation : Evaluation
        :func:`vipopt.requirements.evaluate` of the reduced design and of the full one.

    Returns
    -------
    dict
        ``requirements``: one row per requirement (values, absolute and relative error, each
        verdict; infinite values as None); ``reduced_feasible``, ``full_feasible``,
        ``verdict_agrees``, ``requirements_with_changed_verdict``, ``max_relative_error`` and the
        requirement that sets it.
    """
    full = {r.name: r for r in full_evaluation.requirements}
    rows = [_row(r.name, r.unit, r.value, full[r.name].value, r.passed, full[r.name].passed)
            for r in reduced_evaluation.requirements]
    return _summary(rows, reduced_evaluation.feasible, full_evaluation.feasible)


def table_errors(reduced_table, full_table, requirements):
    """:func:`requirement_errors` for each row of two requirement tables (sweeps, boundaries).

    Parameters
    ----------
    reduced_table, full_table : pandas.DataFrame
        Tables of :func:`vipopt.parameters.evaluate_points`, row by row the same points.
    requirements : Requirements

    Returns
    -------
    list of dict
        One :func:`requirement_errors`-like mapping per row.
    """
    from .requirements import requirement_set

    out = []
    reqs = requirement_set(requirements)
    for i in range(len(full_table)):
        rr, fr = reduced_table.iloc[i], full_table.iloc[i]
        rows = [_row(q.name, q.unit, rr[q.column], fr[q.column], rr[q.pass_column], fr[q.pass_column]) for q in reqs]
        out.append(_summary(rows, rr["feasible"], fr["feasible"]))
    return out
