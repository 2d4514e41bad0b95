"""Study kind ``pareto``: two-objective fronts by the epsilon-constraint method, with IPOPT.

One objective is minimised by the co-design optimiser (:data:`vipopt.optimize.OBJECTIVES`); the
other, the *epsilon quantity*, is held as a constraint at a sequence of levels:

``min_gain_margin_db``, ``max_transmissibility``, ``max_torque_deviation``
    a requirement limit (the gain margin is maximised, the others minimised). The level replaces
    the limit in the requirement set: it enters the solver through its constraint bounds only,
    so the solver is built once (:meth:`vipopt.optimize.CoDesignProblem.set_requirements`).
``strut_stiffness_n_per_m``, ``strut_damping_n_s_per_m``, ``array_fundamental_hz``, ``array_damping_ratio``
    a design variable, bounded above (``epsilon_sense = "min"``) or below (``"max"``) by the level.

Each level is solved from the previous level's optimum and from the base design, and every
solution is re-verified with the exact checks. The points are then filtered for non-dominance.

With ``compare_nsga2 = true`` the same problem (same variables and bounds, the other
requirements as constraints, the epsilon quantity limited to the levels' range) is solved by
pymoo's NSGA-II with an evaluation budget at least as large as the epsilon-constraint run's
(every IPOPT function and derivative call counts as one evaluation), each design evaluated
exactly with the batched evaluator, and the two fronts are compared by hypervolume.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np
import pandas as pd

from .errors import DesignError
from .optimize import OBJECTIVES, CoDesignProblem
from .optimize_study import validate_codesign_options
from .parameters import evaluate_points, requirement_column, requirement_columns
from .plots import axis_label as _label, new_figure
from .report import write_csv
from .study import OptionSpec

__all__ = ["EPSILON_QUANTITIES", "nondominated", "hypervolume_2d", "solve_front", "run_nsga2", "plot_pareto"]

#: Epsilon quantity -> (how it is imposed, the requirement field, sense of the quantity).
EPSILON_QUANTITIES = {
    "min_gain_margin_db": ("requirement", "min_gain_margin_db", "max"),
    "max_transmissibility": ("requirement", "max_transmissibility", "min"),
    "max_torque_deviation": ("requirement", "max_torque_deviation", "min"),
    "strut_stiffness_n_per_m": ("variable", None, None),
    "strut_damping_n_s_per_m": ("variable", None, None),
    "array_fundamental_hz": ("variable", None, None),
    "array_damping_ratio": ("variable", None, None),
}

#: Column name and sense of each objective's exact value.
_OBJECTIVE_COLUMNS = {
    "min_isolation_peak": ("isolation_peak", "min"),
    "max_min_gain_margin": ("min_gain_margin_db", "max"),
    "min_array_fundamental": ("array_fundamental_hz", "min"),
    "min_array_damping": ("array_damping_ratio", "min"),
    "min_strut_stiffness": ("strut_stiffness_n_per_m", "min"),
}

_OPTIONS = (
    OptionSpec("objective", "string", "min_isolation_peak", choices=tuple(OBJECTIVES)),
    OptionSpec("epsilon", "string", "min_gain_margin_db", choices=tuple(EPSILON_QUANTITIES)),
    OptionSpec("epsilon_sense", "string", "", choices=("min", "max")),
    OptionSpec("epsilon_values", "numbers", None),
    OptionSpec("starts", "int", 2, "positive"),
    OptionSpec("seed", "int", 0, "nonnegative"),
    OptionSpec("compare_nsga2", "bool", False),
    OptionSpec("nsga2_population", "int", 40, "positive"),
    OptionSpec("nsga2_min_evaluations", "int", 0, "nonnegative"),
    OptionSpec("gain_margin_band_min_hz", "number", 0.6, "positive"),
    OptionSpec("spare_slots", "int", 6, "positive"),
    OptionSpec("variables", "table", None),
)


def _sense(o):
    kind, _field, sense = EPSILON_QUANTITIES[o["epsilon"]]
    return sense if kind == "requirement" else (o["epsilon_sense"] or "min")


def _validate(o, source, section):
    validate_codesign_options(o, source, section)
    names = [v.name for v in o["_variables"]]
    eps = o["epsilon"]
    same = {("min_isolation_peak", "max_transmissibility"), ("max_min_gain_margin", "min_gain_margin_db"),
            ("min_array_fundamental", "array_fundamental_hz"), ("min_array_damping", "array_damping_ratio"),
            ("min_strut_stiffness", "strut_stiffness_n_per_m")}
    if (o["objective"], eps) in same:
        raise DesignError(f"expected an epsilon quantity other than the objective's own, found {eps!r}", source,
                          f"[{section}] epsilon")
    kind, _field, fixed = EPSILON_QUANTITIES[eps]
    if kind == "requirement" and o["epsilon_sense"] and o["epsilon_sense"] != fixed:
        raise DesignError(f"expected '{fixed}' or nothing ({eps} is {'maximised' if fixed == 'max' else 'minimised'} "
                          f"by definition), found {o['epsilon_sense']!r}", source, f"[{section}] epsilon_sense")
    if kind == "variable":
        var = next((v for v in o["_variables"] if v.name == eps), None)
        if var is None:
            raise DesignError(f"epsilon {eps!r} is a design variable; expected [{section}.variables.{eps}], "
                              f"found {', '.join(names)}", source, f"[{section}] epsilon")
        if var.per_strut:
            raise DesignError("expected a shared (not per-strut) variable as the epsilon quantity, found per_strut",
                              source, f"[{section}.variables.{eps}] per_strut")
    vals = o["epsilon_values"]
    if vals is None:
        raise DesignError("expected a list of epsilon levels, found none", source, f"[{section}] epsilon_values")
    if len(vals) < 2 or len(set(vals)) != len(vals):
        raise DesignError(f"expected at least 2 distinct levels, found {vals!r}", source, f"[{section}] epsilon_values")
    if kind == "variable":
        bad = [v for v in vals if not var.lower <= v <= var.upper]
        if bad:
            raise DesignError(f"expected levels within the variable's bounds [{var.lower:g}, {var.upper:g}], "
                              f"found {bad[0]!r}", source, f"[{section}] epsilon_values")
    elif eps != "min_gain_margin_db" and min(vals) <= 0:
        raise DesignError(f"expected positive limits, found {min(vals)!r}", source, f"[{section}] epsilon_values")
    if o["compare_nsga2"]:
        if any(v.per_strut for v in o["_variables"]):
            raise DesignError("expected shared variables for the NSGA-II comparison, found per_strut", source,
                              f"[{section}] compare_nsga2")
        try:
            import pymoo  # noqa: F401
        except ImportError:
            raise DesignError("the NSGA-II comparison needs pymoo: pip install 'vipopt[pareto]'", source,
                              f"[{section}] compare_nsga2") from None


# ----------------------------------------------------------------------------------------------
# Front algebra
# ----------------------------------------------------------------------------------------------

def nondominated(F, rtol=1e-9):
    """Mask of the rows of F (minimised, shape (n, m)) that no other row dominates.

    A row dominates another when it is no worse in every objective and better by more than
    ``rtol`` (relative to the objective's largest magnitude) in one, so points that differ by
    rounding are all kept. Rows with a non-finite entry are never non-dominated.
    """
    F = np.asarray(F, float)
    ok = np.all(np.isfinite(F), axis=1)
    mask = ok.copy()
    others = F[ok]
    tol = rtol * np.maximum(np.abs(others).max(axis=0), 1e-300) if len(others) else 0.0
    for i in np.flatnonzero(ok):
        # strictly better by more than the tolerance in one objective, no worse in any
        dominated = np.any(np.all(others <= F[i] + tol, axis=1) & np.any(others < F[i] - tol, axis=1))
        mask[i] = not dominated
    return mask


def hypervolume_2d(F, reference):
    """Area dominated by the points F (minimised, shape (n, 2)) and bounded by ``reference``."""
    F = np.asarray(F, float).reshape(-1, 2)
    ref = np.asarray(reference, float)
    F = F[np.all(np.isfinite(F), axis=1) & np.all(F < ref, axis=1)]
    if not len(F) or not np.all(np.isfinite(ref)):
        return 0.0 if np.all(np.isfinite(ref)) else math.nan
    F = F[nondominated(F)]
    F = F[np.argsort(F[:, 0])]
    area, prev_f2 = 0.0, ref[1]
    for f1, f2 in F:
        if f2 < prev_f2:
            area += (ref[0] - f1) * (prev_f2 - f2)
            prev_f2 = f2
    return float(area)


def _minimised(values, sense):
    v = np.asarray(values, float)
    return -v if sense == "max" else v


#: Stand-in for an infinite objective value (an infinite gain margin is the best there is).
BIG = 1e6


def _finite(F):
    """Infinite minimised objectives clipped to +-BIG (NaN stays NaN, and is never a front point)."""
    return np.clip(np.asarray(F, float), -BIG, BIG)


# ----------------------------------------------------------------------------------------------
# epsilon-constraint front
# ----------------------------------------------------------------------------------------------

def _epsilon_value(name, requirements_rows, values):
    """Exact value of the epsilon quantity from a result's requirement rows and variables."""
    if name == "min_gain_margin_db":
        return min(r.value for r in requirements_rows if r.name.startswith("gain_margin_"))
    if name == "max_transmissibility":
        return max(r.value for r in requirements_rows if r.name.startswith("isolation_"))
    if name == "max_torque_deviation":
        return max(r.value for r in requirements_rows if r.name.startswith("torque_deviation_"))
    return float(np.mean(values[name]))


def solve_front(problem, epsilon, levels, sense, starts=2, seed=0, quiet=True):
    """Solve the epsilon-constraint problems, one per level.

    Parameters
    ----------
    problem : CoDesignProblem
        Built once; its requirement set or variable bounds are changed per level.
    epsilon : str
        Key of :data:`EPSILON_QUANTITIES`.
    levels : sequence of float
        Solved from the loosest to the tightest, each warm-started from the previous optimum.
    sense : {"min", "max"}
        Sense of the epsilon quantity: the level is an upper (``"min"``) or lower bound.
    starts : int
        Starts per level, in this order: the previous optimum, for a variable epsilon the base
        design with the variable on the level, the base design, then random points.

    Returns
    -------
    list of (level, best OptimizationResult, list of OptimizationResult)

    Notes
    -----
    After the first pass, every level is re-solved from the best design of any other level that
    also meets this level's bound, where that design is better than the level's own optimum.
    """
    from tqdm import tqdm

    kind, field, _ = EPSILON_QUANTITIES[epsilon]
    base_req = problem.req
    lo, hi = problem.bounds()
    layout, _ = problem._layout()
    order = sorted(levels, reverse=(sense == "min"))  # loosest first
    rng = np.random.default_rng(seed)
    sign = -1.0 if problem.objective_name == "max_min_gain_margin" else 1.0
    out, previous = [], None
    for level in tqdm(order, desc="epsilon levels", disable=quiet, leave=False):
        blo, bhi = lo.copy(), hi.copy()
        if kind == "requirement":
            problem.set_requirements(dataclasses.replace(base_req, **{field: float(level)}))
        else:
            var, sl = layout[epsilon]
            if sense == "min":
                bhi[sl] = var.to_scaled(level)
            else:
                blo[sl] = var.to_scaled(level)
        z0s = ([previous] if previous is not None else []) + [problem.scaled_start()]
        if kind == "variable":  # and a start with the epsilon variable on its new bound
            z_b = np.clip(z0s[-1].copy(), blo, bhi)
            z_b[sl] = var.to_scaled(level)
            z0s.insert(1 if previous is not None else 0, z_b)
        z0s += [blo + rng.uniform(0.1, 0.9, len(blo)) * (bhi - blo) for _ in range(max(starts - len(z0s), 0))]
        results = [problem.solve(z0, start=i, bounds=(blo, bhi)) for i, z0 in enumerate(z0s[:max(starts, 1)])]
        feasible = [r for r in results if r.feasible]
        best = min(feasible, key=lambda r: sign * r.objective) if feasible else results[0]
        if feasible:
            previous = np.clip(problem.scaled_start(best.design), blo, bhi)
        out.append((float(level), best, results, (blo, bhi)))
    # second pass: a design found at one level that meets another level's epsilon bound is a
    # feasible start there; re-solve from it where it is better (the local optimiser can stop in
    # a worse basin at a looser level than at a tighter one)
    for i, (level, best, results, (blo, bhi)) in enumerate(out):
        if kind == "requirement":
            problem.set_requirements(dataclasses.replace(base_req, **{field: float(level)}))
        candidates = [b for (lv, b, _, _) in out if b.feasible and _meets(b, epsilon, level, sense)
                      and (not best.feasible or sign * b.objective < sign * best.objective - 1e-9 * abs(best.objective))]
        if not candidates:
            continue
        start = min(candidates, key=lambda r: sign * r.objective)
        r = problem.solve(np.clip(problem.scaled_start(start.design), blo, bhi), start=len(results), bounds=(blo, bhi))
        results.append(r)
        if r.feasible and (not best.feasible or sign * r.objective < sign * best.objective):
            out[i] = (level, r, results, (blo, bhi))
    if kind == "requirement":
        problem.set_requirements(base_req)
    return [(lv, b, rs) for lv, b, rs, _ in out]


def _meets(result, epsilon, level, sense):
    v = _epsilon_value(epsilon, result.requirements, result.values)
    tol = 1e-9 * max(abs(level), 1.0)
    return v <= level + tol if sense == "min" else v >= level - tol


def _front_table(front, o, objective_column):
    rows = []
    eps = o["epsilon"]
    for level, best, results in front:
        row = {f"epsilon_{eps}": level}
        for name, v in best.values.items():
            row[name] = float(np.mean(v))
            if np.ndim(v):  # per strut: every strut's value too
                for i, x in enumerate(np.ravel(v)):
                    row[f"{name}_{i + 1}"] = float(x)
        row[objective_column] = best.objective
        row[eps] = _epsilon_value(eps, best.requirements, best.values)
        for r in best.requirements:
            row["slack_" + requirement_column(r)] = r.slack
        row["feasible"] = best.feasible
        row["solver_success"] = best.success
        row["solver_status"] = best.status
        row["iterations"] = sum(r.iterations for r in results)
        row["evaluations"] = sum(r.evaluations for r in results)
        row["wall_time_s"] = sum(r.wall_time_s for r in results)
        row["message"] = best.message
        rows.append(row)
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------------------------
# NSGA-II comparison
# ----------------------------------------------------------------------------------------------

def _table_quantity(table, quantity, req):
    """An objective or epsilon quantity (natural units) from an evaluate_points table."""
    if quantity in ("isolation_peak", "max_transmissibility"):
        return np.max(np.column_stack([table[f"isolation_{d}"] for d in req.isolation_directions]), axis=1)
    if quantity == "min_gain_margin_db":
        return np.min(np.column_stack([table[f"gain_margin_{a}_db"] for a in "xyz"]), axis=1)
    if quantity == "max_torque_deviation":
        return np.max(np.column_stack([table[f"torque_deviation_{d}"] for d in ("rx", "ry", "rz")]), axis=1)
    return table[quantity].to_numpy(float)  # a design variable's own column


def run_nsga2(design, variables, o, budget, levels, quiet=True):
    """NSGA-II (pymoo) on the epsilon-constraint run's problem; returns (table, wall time, evaluations)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    eps = o["epsilon"]
    kind, field, _ = EPSILON_QUANTITIES[eps]
    sense = _sense(o)
    objective_column, obj_sense = _OBJECTIVE_COLUMNS[o["objective"]]
    names = [v.name for v in variables]
    req = design.requirements
    lo = np.array([v.scaled_bounds()[0] for v in variables])
    hi = np.array([v.scaled_bounds()[1] for v in variables])
    if kind == "variable":  # the epsilon variable is limited to the levels' range
        j = names.index(eps)
        lo[j] = max(lo[j], variables[j].to_scaled(min(levels)))
        hi[j] = min(hi[j], variables[j].to_scaled(max(levels)))
    # constraints: every requirement but the one the epsilon quantity replaces, plus its range
    replaced = {"min_gain_margin_db": "gain_margin_", "max_transmissibility": "isolation_",
                "max_torque_deviation": "torque_deviation_"}.get(eps, "\0")
    cols = [(col, lo_, hi_) for n, col, lo_, hi_, _ in requirement_columns(req) if not n.startswith(replaced)]
    loosest = min(levels) if sense == "max" else max(levels)
    tightest = max(levels) if sense == "max" else min(levels)
    evaluated = []

    class _VIP(Problem):
        def __init__(self):
            super().__init__(n_var=len(variables), n_obj=2, n_ieq_constr=len(cols) + 2, xl=lo, xu=hi)

        def _evaluate(self, X, out, *args, **kwargs):
            phys = np.column_stack([v.from_scaled(X[:, i]) for i, v in enumerate(variables)])
            t = evaluate_points(design, names, phys, backend="serial", chunk=len(phys))
            f1, f2 = _table_quantity(t, objective_column, req), _table_quantity(t, eps, req)
            G = []
            for col, lo_, hi_ in cols:
                v = t[col].to_numpy(float)
                scale = max(abs(lo_) if math.isfinite(lo_) else 0.0, abs(hi_) if math.isfinite(hi_) else 0.0, 1e-3)
                # slack from the finite bounds only: an infinite gain margin meets GM >= GM_min
                slack = np.minimum(v - lo_ if math.isfinite(lo_) else np.inf, hi_ - v if math.isfinite(hi_) else np.inf)
                G.append(-slack / scale)
            span = max(abs(loosest), abs(tightest), 1e-3)
            # the epsilon quantity stays within the levels' range
            G.append(((loosest - f2) if sense == "max" else (f2 - loosest)) / span)
            G.append(((f2 - tightest) if sense == "max" else (tightest - f2)) / span)
            G = np.nan_to_num(np.column_stack(G), nan=1e6, posinf=1e6, neginf=-1e6)
            F = _finite(np.column_stack([_minimised(f1, obj_sense), _minimised(f2, sense)]))
            out["F"], out["G"] = F, G
            t[objective_column], t[eps] = f1, f2  # a design variable's column keeps its own values
            t["constraint_violation"] = np.maximum(G, 0).sum(axis=1)
            evaluated.append(t)

    pop = o["nsga2_population"]
    n_gen = max(int(math.ceil(budget / pop)), 2)
    t0 = time.perf_counter()
    res = minimize(_VIP(), NSGA2(pop_size=pop), ("n_gen", n_gen), seed=o["seed"], verbose=False)
    wall = time.perf_counter() - t0
    table = pd.concat(evaluated, ignore_index=True)
    table.insert(0, "generation", np.concatenate([np.full(len(t), g) for g, t in enumerate(evaluated)]))
    return table, wall, int(res.algorithm.evaluator.n_eval)


# ----------------------------------------------------------------------------------------------
# Study
# ----------------------------------------------------------------------------------------------

def plot_pareto(front, meta, out, nsga=None):
    """Draw the front (and the NSGA-II points) from the tables."""
    obj, eps = meta["objective_column"], meta["epsilon"]
    fig, ax = new_figure(1, 1, figsize=(7.5, 5.2))
    feas = front["feasible"].to_numpy(bool)
    nd = front["nondominated"].to_numpy(bool)
    if nsga is not None and len(nsga):
        ok = nsga["constraint_violation"].to_numpy(float) <= 0
        ax.plot(nsga[eps][ok], nsga[obj][ok], ".", color="0.75", ms=3, label="NSGA-II, feasible evaluations")
        nd2 = nsga["nondominated"].to_numpy(bool)
        order = np.argsort(nsga[eps][nd2].to_numpy(float))
        ax.plot(nsga[eps][nd2].to_numpy(float)[order], nsga[obj][nd2].to_numpy(float)[order], "s--", color="C1",
                ms=4, lw=1, label="NSGA-II front")
    order = np.argsort(front[eps][nd].to_numpy(float))
    ax.plot(front[eps][nd].to_numpy(float)[order], front[obj][nd].to_numpy(float)[order], "o-", color="C0",
            label="epsilon-constraint (IPOPT), non-dominated")
    other = feas & ~nd
    if other.any():
        ax.plot(front[eps][other], front[obj][other], "o", mfc="none", color="C0", label="dominated")
    if (~feas).any():
        ax.plot(front[f"epsilon_{eps}"][~feas], front[obj][~feas], "rx", label="level infeasible")
    ax.set_xlabel(_label(eps) + f" ({'maximised' if meta['epsilon_sense'] == 'max' else 'minimised'})")
    ax.set_ylabel(_label(obj) + f" ({'maximised' if meta['objective_sense'] == 'max' else 'minimised'})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{meta['study']}: Pareto front")
    fig.savefig(out / "pareto.png", dpi=130)
    return ["pareto.png"]


def _run(study, out, quiet):
    o = study.options
    design = study.design
    variables = o["_variables"]
    objective_column, obj_sense = _OBJECTIVE_COLUMNS[o["objective"]]
    sense = _sense(o)
    t0 = time.perf_counter()
    problem = CoDesignProblem(design, variables, o["objective"], gain_margin_band_min_hz=o["gain_margin_band_min_hz"],
                              spare_slots=o["spare_slots"])
    front = solve_front(problem, o["epsilon"], o["epsilon_values"], sense, o["starts"], o["seed"], quiet)
    eps_wall = time.perf_counter() - t0
    table = _front_table(front, o, objective_column)
    F = _finite(np.column_stack([_minimised(table[objective_column], obj_sense),
                                 _minimised(table[o["epsilon"]], sense)]))
    F[~table["feasible"].to_numpy(bool)] = np.nan
    table["nondominated"] = nondominated(F)
    write_csv(table, out / "pareto.csv")
    from .design_io import design_to_toml

    (out / "designs").mkdir()
    for i, (level, best, _) in enumerate(front):
        head = (f"# {study.name}: epsilon level {i} ({o['epsilon']} = {level:g}), objective {o['objective']} = "
                f"{best.objective:.6g}, exact checks {'pass' if best.feasible else 'FAIL'}."
                + (f"\n# [requirements] {EPSILON_QUANTITIES[o['epsilon']][1]} holds the level, not the base limit."
                   if EPSILON_QUANTITIES[o["epsilon"]][0] == "requirement" else ""))
        (out / "designs" / f"level_{i:02d}.toml").write_text(design_to_toml(best.design, head))
    eps_evals = int(table["evaluations"].sum())
    meta = {"study": study.name, "objective": o["objective"], "objective_column": objective_column,
            "objective_sense": obj_sense, "epsilon": o["epsilon"], "epsilon_sense": sense}
    info = {"solver": {"build_time_s": problem.build_time_s, "wall_time_s": eps_wall, "evaluations": eps_evals,
                       "levels": [{"level": lv, "status": b.status, "success": b.success, "feasible": b.feasible}
                                  for lv, b, _ in front]}, **meta}
    nsga = None
    comparison = None
    if o["compare_nsga2"]:
        budget = max(eps_evals, o["nsga2_min_evaluations"])
        nsga, wall, n_eval = run_nsga2(design, variables, o, budget, o["epsilon_values"], quiet)
        G_ok = nsga["constraint_violation"].to_numpy(float) <= 0
        F2 = _finite(np.column_stack([_minimised(nsga[objective_column], obj_sense),
                                      _minimised(nsga[o["epsilon"]], sense)]))
        F2[~G_ok] = np.nan
        nsga["nondominated"] = nondominated(F2)
        write_csv(nsga, out / "nsga2_evaluations.csv")
        Fe = F[table["nondominated"].to_numpy(bool)]
        Fn = F2[nsga["nondominated"].to_numpy(bool)]
        both = np.vstack([Fe, Fn]) if len(Fn) else Fe
        # the reference point: 5 % of the epsilon front's extent beyond its worst point (or the
        # NSGA-II front's when no level was feasible)
        basis = Fe if len(Fe) else Fn if len(Fn) else np.full((1, 2), np.nan)
        with warnings.catch_warnings():  # no front at all: a NaN reference, and NaN hypervolumes
            warnings.simplefilter("ignore", RuntimeWarning)
            span = np.nanmax(basis, axis=0) - np.nanmin(basis, axis=0)
            ref = np.nanmax(basis, axis=0) + 0.05 * np.where(span > 0, span, np.abs(np.nanmax(basis, axis=0)) + 1e-12)
        comparison = pd.DataFrame([
            {"method": "epsilon_constraint_ipopt", "hypervolume": hypervolume_2d(Fe, ref), "evaluations": eps_evals,
             "wall_time_s": eps_wall, "front_points": len(Fe),
             "points_dominated_by_other_front": int(_dominated_by(Fe, Fn))},
            {"method": "nsga2_pymoo", "hypervolume": hypervolume_2d(Fn, ref), "evaluations": n_eval,
             "wall_time_s": wall, "front_points": len(Fn),
             "points_dominated_by_other_front": int(_dominated_by(Fn, Fe))}])
        gaps = _gaps_to_front(Fe, Fn)
        comparison["median_relative_gap_to_epsilon_front"] = [0.0, float(np.median(gaps)) if len(gaps) else math.nan]
        comparison["min_relative_gap_to_epsilon_front"] = [0.0, float(np.min(gaps)) if len(gaps) else math.nan]
        comparison["reference_point"] = str(_natural(ref, obj_sense, sense))
        write_csv(comparison, out / "comparison.csv")
        info["nsga2"] = {"evaluations": n_eval, "wall_time_s": wall, "population": o["nsga2_population"],
                         "reference_point_natural_units": _natural(ref, obj_sense, sense),
                         "combined_points": len(both)}
    plot_pareto(table, meta, out, nsga)
    (out / "summary.md").write_text(_summary(study, table, meta, comparison, problem, eps_wall))
    return info


def _natural(ref, obj_sense, sense):
    return [float(-ref[0] if obj_sense == "max" else ref[0]), float(-ref[1] if sense == "max" else ref[1])]


def _gaps_to_front(Fe, Fn):
    """Relative excess of each NSGA-II front point's first objective over the epsilon front,
    interpolated linearly at the same second objective (minimised forms; points outside the
    epsilon front's range of the second objective are left out)."""
    if len(Fe) < 2 or not len(Fn):
        return np.array([])
    order = np.argsort(Fe[:, 1])
    x, y = Fe[order, 1], Fe[order, 0]
    inside = (Fn[:, 1] >= x[0]) & (Fn[:, 1] <= x[-1])
    ref = np.interp(Fn[inside, 1], x, y)
    return (Fn[inside, 0] - ref) / np.maximum(np.abs(ref), 1e-300)


def _dominated_by(A, B):
    """How many rows of A some row of B dominates (minimised)."""
    if not len(A) or not len(B):
        return 0
    return sum(bool(np.any(np.all(B <= a, axis=1) & np.any(B < a, axis=1))) for a in A)


def _summary(study, table, meta, comparison, problem, wall):
    o = study.options
    obj, eps = meta["objective_column"], meta["epsilon"]
    lines = [f"# Pareto front: {study.name}", "",
             f"Objective `{o['objective']}` ({OBJECTIVES[o['objective']]}), minimised by IPOPT; epsilon quantity "
             f"`{eps}` ({'maximised' if meta['epsilon_sense'] == 'max' else 'minimised'}), held as a constraint "
             f"at {len(table)} levels. Variables: "
             + ", ".join(f"`{v.name}` in [{v.lower:g}, {v.upper:g}]" for v in problem.variables) + ".",
             f"Solver built once ({problem.build_time_s:.2f} s); {int(table['evaluations'].sum())} model evaluations "
             f"and {wall:.1f} s for the front. Every point is re-verified with the exact checks.", "",
             f"| level | {obj} | {eps} | feasible | non-dominated | IPOPT status |", "|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {r[f'epsilon_{eps}']:.5g} | {r[obj]:.5g} | {r[eps]:.5g} | {r.feasible} | "
                     f"{r.nondominated} | {r.solver_status} |")
    if comparison is not None:
        lines += ["", "## Against NSGA-II (pymoo)", "",
                  "Same variables and bounds, the other requirements as constraints, the epsilon quantity limited to "
                  "the levels' range (between the loosest and the tightest level); each NSGA-II design evaluated exactly by the batched evaluator. Hypervolume in "
                  "the minimised objectives, reference point (natural units) "
                  f"{comparison['reference_point'].iloc[0]}.", "",
                  "| method | hypervolume | evaluations | wall time (s) | front points | points dominated by the other front |",
                  "|---|---|---|---|---|---|"]
        for _, r in comparison.iterrows():
            lines.append(f"| {r.method} | {r.hypervolume:.5g} | {r.evaluations} | {r.wall_time_s:.1f} | "
                         f"{r.front_points} | {r.points_dominated_by_other_front} |")
        g = comparison.iloc[1]
        worse = "higher" if meta["objective_sense"] == "min" else "lower"
        lines += ["", "Hypervolume rewards the number of points as well as their quality: the epsilon-constraint front "
                  "has one point per level, NSGA-II keeps every non-dominated design it evaluated. At equal "
                  f"`{eps}`, the NSGA-II front's `{obj}` is {worse} (worse) than the epsilon front, interpolated "
                  f"linearly between levels, by a median of {100 * g.median_relative_gap_to_epsilon_front:.2f} % "
                  f"(smallest {100 * g.min_relative_gap_to_epsilon_front:.2f} %; negative where the interpolation "
                  "between two levels is worse than the true front)."]
    lines += ["", "Files: `pareto.csv` (levels, variables, objectives, every requirement's slack, feasible and "
              "non-dominated flags, solver status), `designs/level_NN.toml` (every level's design)" + (", `nsga2_evaluations.csv`, `comparison.csv`" if comparison
                                                       is not None else "") + ", `pareto.png`.", ""]
    return "\n".join(lines)


def _replot(out, run):
    nsga = pd.read_csv(out / "nsga2_evaluations.csv") if (out / "nsga2_evaluations.csv").exists() else None
    return plot_pareto(pd.read_csv(out / "pareto.csv"), run, out, nsga)


def _register():
    from .studies import register

    register("pareto", _OPTIONS, _run, _validate, "two-objective fronts by the epsilon-constraint method (IPOPT)",
             plot=_replot)


_register()
