"""Study kind ``optimize``: constrained co-design with IPOPT from a study file.

::

    [optimize]
    objective = "min_isolation_peak"       # see vipopt.optimize.OBJECTIVES
    starts = 3                             # multi-start: the design itself plus random points
    min_phase_margin_deg = 30.0            # optional smooth phase-margin constraint (0 = none)

    [optimize.variables.strut_stiffness_n_per_m]
    lower = 2e4
    upper = 1e6
    scale = "log"                          # or "linear"
    per_strut = false
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .errors import DesignError
from .optimize import OBJECTIVES, VARIABLES, CoDesignProblem, DesignVariable
from .plots import new_figure
from .report import write_csv
from .requirements import evaluate
from .study import OptionSpec

__all__ = ["variables_from_table"]

_OPTIONS = (
    OptionSpec("objective", "string", "min_isolation_peak", choices=tuple(OBJECTIVES)),
    OptionSpec("starts", "int", 3, "positive"),
    OptionSpec("seed", "int", 0, "nonnegative"),
    OptionSpec("min_phase_margin_deg", "number", 0.0, "nonnegative"),
    OptionSpec("gain_margin_band_min_hz", "number", 0.6, "positive"),
    OptionSpec("spare_slots", "int", 6, "nonnegative"),
    OptionSpec("variables", "table", None),
)
_VAR_KEYS = ("lower", "upper", "scale", "per_strut")


def variables_from_table(table, source, section):
    """DesignVariable objects from ``[<section>.variables.<name>]`` tables, validated."""
    if not table:
        raise DesignError(f"expected at least one table [{section}.variables.<name>] with <name> from "
                          f"{', '.join(VARIABLES)}", source, f"[{section}] variables")
    out = []
    for name, spec in table.items():
        key = f"[{section}.variables.{name}]"
        if name not in VARIABLES:
            raise DesignError(f"unknown design variable; expected one of {', '.join(VARIABLES)}", source, key)
        if not isinstance(spec, dict):
            raise DesignError(f"expected a table with {', '.join(_VAR_KEYS)}, found {spec!r}", source, key)
        for k in spec:
            if k not in _VAR_KEYS:
                raise DesignError(f"unknown key; allowed keys are {', '.join(_VAR_KEYS)}", source, f"{key} {k}")
        for k in ("lower", "upper"):
            v = spec.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DesignError(f"expected a finite number, found {v!r}", source, f"{key} {k}")
        lo, hi = float(spec["lower"]), float(spec["upper"])
        if not lo < hi:
            raise DesignError(f"expected lower < upper, found {lo!r} >= {hi!r}", source, f"{key} upper")
        scale = spec.get("scale", "log")
        if scale not in ("log", "linear"):
            raise DesignError(f"expected 'log' or 'linear', found {scale!r}", source, f"{key} scale")
        if scale == "log" and lo <= 0:
            raise DesignError(f"expected a positive lower bound on a log scale, found {lo!r}", source, f"{key} lower")
        if name == "array_damping_ratio" and not (0 <= lo and hi <= 1):
            raise DesignError(f"expected bounds within [0, 1], found [{lo!r}, {hi!r}]", source, f"{key} lower")
        per = spec.get("per_strut", False)
        if not isinstance(per, bool) or (per and not name.startswith("strut_")):
            raise DesignError(f"expected true or false (true only for strut variables), found {per!r}",
                              source, f"{key} per_strut")
        out.append(DesignVariable(name, lo, hi, scale, per))
    return out


def check_codesign_design(design, variables, source, section):
    """Refuse a base design or variable bounds that the co-design model cannot represent.

    The symbolic model gives every array mode one damping ratio, so the base design's arrays
    must share one; the bounds must be values the design file accepts.
    """
    from .parameters import validate_value

    if design.arrays:
        zetas = np.concatenate([np.asarray(a.damping_ratio, float) for a in design.arrays])
        if not np.all(zetas == zetas[0]):
            raise DesignError(f"expected one damping ratio for every array mode (the co-design model varies one), "
                              f"found {sorted(set(zetas.tolist()))}", source, f"[{section}]")
    elif any(v.name.startswith("array_") for v in variables):
        raise DesignError("the design has no arrays to vary", source, f"[{section}.variables]")
    for v in variables:
        for bound in ("lower", "upper"):
            validate_value(design, v.name, getattr(v, bound), source, f"[{section}.variables.{v.name}] {bound}")


def validate_codesign_options(options, source, section):
    """The variables of an ``optimize`` or ``pareto`` table, checked against the design and objective."""
    options["_variables"] = variables_from_table(options["variables"], source, section)
    check_codesign_design(options["_design"], options["_variables"], source, section)
    names = [v.name for v in options["_variables"]]
    need = {"min_array_fundamental": "array_fundamental_hz", "min_array_damping": "array_damping_ratio",
            "min_strut_stiffness": "strut_stiffness_n_per_m"}.get(options["objective"])
    if need and need not in names:
        raise DesignError(f"objective {options['objective']!r} needs the variable {need}, found {', '.join(names)}",
                          source, f"[{section}] objective")


_validate = validate_codesign_options


def _requirement_rows(ev_paper, ev_opt):
    rows = []
    for a, b in zip(ev_paper.requirements, ev_opt.requirements):
        rows.append({"requirement": a.name, "lower": a.lower, "upper": a.upper,
                     "paper_value": a.value, "paper_slack": a.slack, "paper_passed": a.passed,
                     "optimum_value": b.value, "optimum_slack": b.slack, "optimum_passed": b.passed})
    return pd.DataFrame(rows)


def _run(study, out, quiet):
    from tqdm import tqdm

    o = study.options
    design = study.design
    pm = o["min_phase_margin_deg"] or None
    problem = CoDesignProblem(design, o["_variables"], o["objective"], min_phase_margin_deg=pm,
                              gain_margin_band_min_hz=o["gain_margin_band_min_hz"], spare_slots=o["spare_slots"])
    lo, hi = problem.bounds()
    rng = np.random.default_rng(o["seed"])
    starts = [problem.scaled_start()] + [lo + rng.uniform(0.1, 0.9, len(lo)) * (hi - lo) for _ in range(o["starts"] - 1)]
    results = [problem.solve(z0, start=i) for i, z0 in enumerate(tqdm(starts, desc="starts", disable=quiet, leave=False))]
    sign = -1.0 if o["objective"] == "max_min_gain_margin" else 1.0
    feasible = [r for r in results if r.feasible]
    best = min(feasible, key=lambda r: sign * r.objective) if feasible else None

    rows = []
    for r in results:
        row = {"start": r.start, "best": best is r, "feasible": r.feasible, "solver_success": r.success,
               "solver_status": r.status, "objective": r.objective, "iterations": r.iterations,
               "exchange_rounds": r.exchange_rounds, "wall_time_s": r.wall_time_s,
               "active_requirements": ";".join(r.active), "message": r.message}
        for name, v in r.values.items():
            if np.ndim(v):
                for i, x in enumerate(v):
                    row[f"{name}_{i + 1}"] = float(x)
            else:
                row[name] = float(v)
        rows.append(row)
    table = pd.DataFrame(rows)
    write_csv(table, out / "optimum.csv")
    ev_paper = evaluate(design)
    chosen = best or results[0]
    ev_opt = evaluate(chosen.design)
    comparison = _requirement_rows(ev_paper, ev_opt)
    write_csv(comparison, out / "requirements_comparison.csv")
    write_csv(pd.DataFrame(chosen.smooth_constraints), out / "smooth_constraints.csv")
    (out / "optimum_design.toml").write_text(_design_toml(chosen.design))

    history = pd.DataFrame([{"start": r.start, "best": r is best, "iteration": i, "objective_scaled": obj,
                             "primal_infeasibility": pr, "dual_infeasibility": du}
                            for r in results for i, (obj, pr, du) in
                            enumerate(zip(r.history["obj"], r.history["inf_pr"], r.history["inf_du"]))],
                           columns=["start", "best", "iteration", "objective_scaled", "primal_infeasibility",
                                    "dual_infeasibility"])
    write_csv(history, out / "convergence.csv")
    plot_convergence(history, {"study": study.name, "objective": o["objective"]}, out)
    (out / "summary.md").write_text(_summary(study, problem, results, best, comparison))
    return {"solver": {"build_time_s": problem.build_time_s,
                       "starts": [{"start": r.start, "status": r.status, "success": r.success, "feasible": r.feasible,
                                   "iterations": r.iterations, "exchange_rounds": r.exchange_rounds,
                                   "wall_time_s": r.wall_time_s} for r in results]},
            "feasible_optimum_found": best is not None, "study": study.name, "objective": o["objective"]}


def plot_convergence(history, meta, out):
    """IPOPT's objective and primal infeasibility per iteration, one line per start."""
    fig, axes = new_figure(1, 2, figsize=(12, 4.2))
    for start, h in history.groupby("start"):
        label = f"start {start}" + (" (best)" if bool(h["best"].iloc[0]) else "")
        axes[0].plot(h["iteration"], h["objective_scaled"], label=label)
        axes[1].semilogy(h["iteration"], np.maximum(h["primal_infeasibility"].to_numpy(float), 1e-16), label=label)
    for ax, ylabel in zip(axes, ("objective (scaled)", "primal infeasibility")):
        ax.set_xlabel("IPOPT iteration (all exchange rounds)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{meta['study']}: IPOPT convergence, objective {meta['objective']}")
    fig.savefig(out / "convergence.png", dpi=130)
    return ["convergence.png"]


def _replot(out, run):
    return plot_convergence(pd.read_csv(out / "convergence.csv"), run, out)


def _design_toml(design):
    from .design_io import design_to_toml

    return design_to_toml(design, "# Optimum of the co-design study (vipopt run); every value written out.")


def _summary(study, problem, results, best, comparison):
    o = study.options
    lines = [f"# Co-design: {study.name}", "",
             f"Objective: `{o['objective']}` ({OBJECTIVES[o['objective']]}). Variables:", ""]
    for v in problem.variables:
        lines.append(f"- `{v.name}` in [{v.lower:g}, {v.upper:g}], {v.scale} scale" + (", per strut" if v.per_strut else ""))
    lines += ["", f"IPOPT through CasADi `nlpsol`, built once ({problem.build_time_s:.2f} s) and reused for "
              f"{len(results)} starts; sample frequencies and exchange slots are solver parameters.", "",
              "| start | status | exact feasible | objective | iterations | exchange rounds | wall time (s) |",
              "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.start}{' (best)' if r is best else ''} | {r.status} | {r.feasible} | {r.objective:.6g} | "
                     f"{r.iterations} | {r.exchange_rounds} | {r.wall_time_s:.1f} |")
    lines.append("")
    if best is None:
        lines += ["**No start reached a design that passes the exact checks.** The least-violating",
                  "start's requirements are compared below; the study's requirement set may be infeasible.", ""]
    else:
        lines += ["Optimum: " + ", ".join(f"{k} = {np.round(v, 6) if np.ndim(v) else f'{v:.6g}'}" for k, v in best.values.items()),
                  "", f"Active requirements at the optimum (exact): {', '.join(best.active) or 'none'}.", ""]
    lines += ["## Every requirement, paper design against the optimum (exact checks)", "",
              "| requirement | bounds | paper | pass | optimum | pass |", "|---|---|---|---|---|---|"]
    for _, r in comparison.iterrows():
        lines.append(f"| {r.requirement} | [{r.lower:g}, {r.upper:g}] | {r.paper_value:.5g} | {'yes' if r.paper_passed else 'NO'} | "
                     f"{r.optimum_value:.5g} | {'yes' if r.optimum_passed else 'NO'} |")
    lines += ["", "The smooth constraints of the last round are in `smooth_constraints.csv`; the optimum",
              "design file is `optimum_design.toml`. Every reported optimum is re-verified with the exact",
              "checks (Hamiltonian band peaks, exact margins, closed-loop eigenvalues).", ""]
    return "\n".join(lines)


def _register():
    from .studies import register

    register("optimize", _OPTIONS, _run, _validate, "constrained co-design with IPOPT (multi-start, exact re-check)",
             plot=_replot)


_register()
