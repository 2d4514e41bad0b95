"""What the gradient engines cost: the co-design, the epsilon-constraint fronts against NSGA-II,
and the study runs, with a profile of where IPOPT's time goes.

Run:  python benchmarks/bench_fronts.py [--parts formulation,codesign,front,studies]
      [--studies codesign,attitude_loop,...] [--repeat R] [--dense-levels N] [--out results/benchmarks]

One BLAS thread, everything in this process, alternatives side by side:

formulation
    The co-design problem of studies/codesign.toml solved from the paper's design with the
    solver graph as it was (CasADi's QR for every dense solve, a linear solve per loop axis, all
    six wrench columns solved at every frequency, cold exchange rounds) and as it is (LAPACK LU,
    the three loops from one closed-form 3 x 3 inverse, only the columns each constraint needs,
    warm exchange rounds); the variants alternated, fastest of R rounds. IPOPT's time is split
    into its callbacks (objective, constraints, their Jacobian, the Lagrangian's Hessian) and its
    own (the rest of its wall time), with the exact checks beside.
codesign
    studies/codesign.toml's starts as the study runs them (vipopt.studies.optimize), before
    (the old graph, cold rounds, random starts) and after (the study file as committed).
front
    pareto_isolation_gain_margin's problem: the epsilon-constraint front before (old graph, cold
    starts, 2 starts a level) and after (the study file's options), a dense front (N levels,
    warm-started), and NSGA-II on the batched evaluator; the hypervolume of each against its
    wall time, every front with the same reference point (the study's rule on the before front).
studies
    ``vipopt run`` of each study into a temporary folder: its wall time against the committed
    results/<study>/run.json.

Not in the script, tried once by hand: CasADi's ``jit`` (``compiler = "shell"``, gcc -O1, CasADi's
QR, since LAPACK LU has no generated C) on the codesign NLP wrote 22 MB of C (489,000 lines) that
had not compiled after 300 s, against a 0.9 s build; code generation would need a cache of the
compiled solver across runs to pay.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: The solver graph and exchange rounds before and after this benchmark's changes.
FORMULATIONS = {"before": {"LINEAR_SOLVER": "qr", "CLOSED_FORM_LOOPS": False, "SOLVE_NEEDED_COLUMNS": False,
                           "WARM_EXCHANGE": False, "STOP_WHEN_INFEASIBLE": False},
                "after": {"LINEAR_SOLVER": "lapacklu", "CLOSED_FORM_LOOPS": True, "SOLVE_NEEDED_COLUMNS": True,
                          "WARM_EXCHANGE": True, "STOP_WHEN_INFEASIBLE": True}}

PARETO_STUDIES = ("pareto_isolation_gain_margin", "pareto_stiffness_isolation", "pareto_bandwidth_isolation",
                  "pareto_strut_models", "pareto_array_frequency_damping")


@contextlib.contextmanager
def formulation(name):
    """The module switches of one formulation, restored on leaving."""
    import vipopt.optimize as opt

    switches = FORMULATIONS[name]
    def owner(k):   # the graph switches are module constants, the solve switches class attributes
        return opt.CoDesignProblem if hasattr(opt.CoDesignProblem, k) else opt

    saved = {k: getattr(owner(k), k) for k in switches}
    for k, v in switches.items():
        setattr(owner(k), k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(owner(k), k, v)


def _load(name):
    from vipopt.studies.spec import load_study

    return load_study(ROOT / "studies" / f"{name}.toml")


def _problem(study, o=None):
    from vipopt.optimize import CoDesignProblem, ipopt_hessian_options

    o = study.options if o is None else o
    return CoDesignProblem(study.design, o["variables"], o["objective"],
                           gain_margin_band_min_hz=o["gain_margin_band_min_hz"], spare_slots=o["spare_slots"],
                           ipopt_options=ipopt_hessian_options(o["hessian"]))


def _split(profile, iterations):
    """IPOPT's time by callback, its own, and the exact checks (s), per iteration (ms)."""
    total = profile.get("ipopt_wall_s", 0.0)
    parts = {"objective": profile.get("wall_nlp_f_s", 0.0) + profile.get("wall_nlp_grad_f_s", 0.0),
             "constraints": profile.get("wall_nlp_g_s", 0.0), "jacobian": profile.get("wall_nlp_jac_g_s", 0.0),
             "hessian": profile.get("wall_nlp_hess_l_s", 0.0)}
    parts["ipopt_own"] = max(total - sum(parts.values()), 0.0)
    parts["exact_checks"] = profile.get("exact_check_s", 0.0)
    out = {f"{k}_s": v for k, v in parts.items()}
    out["ipopt_wall_s"] = total
    out["ms_per_iteration"] = 1e3 * total / max(iterations, 1)
    return out


def bench_formulation(repeat):
    study = _load("codesign")
    best = {}
    for _ in range(max(repeat, 1)):
        for name in FORMULATIONS:
            with formulation(name):
                t0 = time.perf_counter()
                problem = _problem(study)
                build = time.perf_counter() - t0
                r = problem.solve()
            row = {"formulation": name, "build_s": build, "solve_s": r.wall_time_s, "iterations": r.iterations,
                   "ipopt_calls": r.profile["ipopt_calls"], "iterations_per_call": r.profile["iterations_per_call"],
                   "exchange_rounds": r.exchange_rounds, "objective": r.objective, "feasible": bool(r.feasible),
                   **_split(r.profile, r.iterations)}
            if name not in best or row["solve_s"] < best[name]["solve_s"]:
                best[name] = row
    return list(best.values())


def bench_codesign():
    from vipopt.studies.optimize import _solve_starts

    study = _load("codesign")
    out = []
    for label, form, overrides in (("before: old graph, cold rounds, random starts", "before", {"start_scan": 0}),
                                   ("after: studies/codesign.toml as committed", "after", {})):
        o = {**study.options, **overrides}
        with formulation(form):
            t0 = time.perf_counter()
            problem, results, best = _solve_starts(study.design, o["variables"], o, True)
            wall = time.perf_counter() - t0
        prof = {}
        for r in results:
            for k, v in r.profile.items():
                if isinstance(v, (int, float)):
                    prof[k] = prof.get(k, 0) + v
        its = sum(r.iterations for r in results)
        out.append({"variant": label, "wall_time_s": wall, "build_s": problem.build_time_s, "starts": len(results),
                    "iterations": its, "exchange_rounds": sum(r.exchange_rounds for r in results),
                    "best_objective": None if best is None else best.objective,
                    "objectives": [r.objective for r in results], **_split(prof, its)})
    return out


def _front_points(front, epsilon, obj_sense, eps_sense):
    from vipopt.pareto import epsilon_value, finite, minimised

    pts = [(b.objective, epsilon_value(epsilon, b)) for _, b, _ in front if b.feasible]
    if not pts:
        return np.zeros((0, 2))
    a = np.array(pts, float)
    return finite(np.column_stack([minimised(a[:, 0], obj_sense), minimised(a[:, 1], eps_sense)]))


def bench_front(dense_levels):
    from vipopt.optimize import OBJECTIVES
    from vipopt.pareto import (EPSILON_QUANTITIES, finite, hypervolume_2d, minimised, natural_units, nondominated,
                               run_nsga2, solve_front)
    from vipopt.studies.pareto import _sense

    study = _load("pareto_isolation_gain_margin")
    o = study.options
    sense = _sense(o)
    obj_column, obj_sense = OBJECTIVES[o["objective"]].column, OBJECTIVES[o["objective"]].sense
    eps_column = EPSILON_QUANTITIES[o["epsilon"]].column
    runs = {}

    def run(label, form, levels, starts, scan, warm):
        with formulation(form):
            t0 = time.perf_counter()
            problem = _problem(study)
            front = solve_front(problem, o["epsilon"], levels, sense, starts, o["seed"], True, scan=scan,
                                warm_start=warm)
            wall = time.perf_counter() - t0
        results = [r for _, _, rs in front for r in rs]
        runs[label] = {"front": front, "wall": wall, "starts": max(starts, 1),
                       "evaluations": int(sum(r.evaluations for r in results)),
                       "iterations": int(sum(r.iterations for r in results)), "solves": len(results),
                       "feasible_levels": int(sum(b.feasible for _, b, _ in front)), "levels": len(levels)}

    run("before: old graph, cold, 2 starts a level", "before", o["epsilon_values"], 2, 0, False)
    run("after: the study file's options", "after", o["epsilon_values"], o["starts"], o["start_scan"],
        o["warm_start"])
    dense = list(np.linspace(min(o["epsilon_values"]), max(o["epsilon_values"]), dense_levels))
    run(f"after, {dense_levels} levels", "after", dense, 1, o["start_scan"], True)
    before = runs["before: old graph, cold, 2 starts a level"]
    Fe = _front_points(before["front"], o["epsilon"], obj_sense, sense)
    Fe = Fe[nondominated(Fe)]
    span = Fe.max(axis=0) - Fe.min(axis=0)
    ref = Fe.max(axis=0) + 0.05 * np.where(span > 0, span, np.abs(Fe.max(axis=0)) + 1e-12)
    # NSGA-II with the study's budget rule (at least as many evaluations as the epsilon front)
    budget = max(before["evaluations"], o["nsga2_min_evaluations"])
    nsga, wall, n_eval = run_nsga2(study.design, o["variables"], o["objective"], o["epsilon"], sense,
                                   o["epsilon_values"], budget, o["nsga2_population"], o["seed"])
    ends = nsga.attrs.get("generation_end_s", [])
    ok = nsga["constraint_violation"].to_numpy(float) <= 0
    F2 = finite(np.column_stack([minimised(nsga[obj_column], obj_sense), minimised(nsga[eps_column], sense)]))
    F2[~ok] = np.nan
    gen = nsga["generation"].to_numpy(int)
    nsga_trace = [(float(t), hypervolume_2d(F2[gen <= g], ref)) for g, t in enumerate(ends)]
    nsga_hv = hypervolume_2d(F2, ref)
    rows = []
    for label, r in runs.items():
        F = _front_points(r["front"], o["epsilon"], obj_sense, sense)
        rows.append({"method": "epsilon-constraint (IPOPT): " + label, "hypervolume": hypervolume_2d(F, ref),
                     "wall_time_s": r["wall"], "evaluations": r["evaluations"], "ipopt_iterations": r["iterations"],
                     "solves": r["solves"], "levels": r["levels"], "feasible_levels": r["feasible_levels"]})
    rows.append({"method": "NSGA-II (pymoo), batched evaluator", "hypervolume": nsga_hv, "wall_time_s": wall,
                 "evaluations": n_eval, "levels": None, "feasible_levels": None})
    # the dense front's hypervolume against time: level by level in the order solved (loosest
    # first), each level's first-pass best at the time its starts ended, then the final front
    # (after the second pass) at the run's wall time
    label = f"after, {dense_levels} levels"
    d = runs[label]
    elapsed, pts, trace = 0.0, [], []
    for _, _, rs in d["front"]:
        first = rs[:d["starts"]]
        elapsed += sum(r.wall_time_s for r in first)
        feasible = [r for r in first if r.feasible]
        if feasible:
            pts.append(min(feasible, key=lambda r: r.objective if obj_sense == "min" else -r.objective))
        F = _front_points([(None, q, None) for q in pts], o["epsilon"], obj_sense, sense)
        trace.append((float(elapsed), hypervolume_2d(F, ref)))
    F = _front_points(d["front"], o["epsilon"], obj_sense, sense)
    trace.append((float(d["wall"]), hypervolume_2d(F, ref)))
    reach_ipopt = next((t for t, hv in trace if hv >= nsga_hv), None)
    reach_nsga = next((t for t, hv in nsga_trace if hv >= nsga_hv), None)
    return {"reference_point_natural_units": natural_units(ref, obj_sense, sense), "rows": rows,
            "dense_ipopt_trace": trace, "nsga2_trace": nsga_trace,
            "nsga2_final_hypervolume": nsga_hv, "ipopt_time_to_nsga2_hypervolume_s": reach_ipopt,
            "nsga2_time_to_its_final_hypervolume_s": reach_nsga}


def bench_studies(names, keep=None, baseline=None):
    from vipopt.studies.spec import load_study, run_study

    rows = []
    for name in names:
        study = load_study(ROOT / "studies" / f"{name}.toml")
        with tempfile.TemporaryDirectory() as tmp:
            where = keep or tmp
            t0 = time.perf_counter()
            run_study(study, where, quiet=True)
            wall = time.perf_counter() - t0
            info = json.loads((Path(where) / study.name / "run.json").read_text())
        committed = json.loads((ROOT / "results" / name / "run.json").read_text()).get("wall_time_s")
        before = None
        if baseline:   # the run record at an earlier commit, for the before/after table
            import subprocess

            try:
                before = json.loads(subprocess.run(["git", "show", f"{baseline}:results/{name}/run.json"], cwd=ROOT,
                                                   capture_output=True, text=True, check=True).stdout)["wall_time_s"]
            except (subprocess.CalledProcessError, OSError, KeyError, ValueError):
                before = None
        rows.append({"study": name, "wall_time_s": wall, "committed_wall_time_s": committed,
                     "baseline_wall_time_s": before,
                     "verdict": info.get("verdict", {}).get("text"), "solver_profile": info.get("solver", {}).get(
                         "profile")})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", default="formulation,codesign,front,studies")
    parser.add_argument("--studies", default=",".join(("codesign", "attitude_loop") + PARETO_STUDIES))
    parser.add_argument("--repeat", type=int, default=2, help="formulation rounds, fastest kept (default 2)")
    parser.add_argument("--dense-levels", type=int, default=33)
    parser.add_argument("--baseline", default="3b5a7cd", help="commit whose results/<study>/run.json wall times "
                        "are the 'before' column (default: 3b5a7cd, before this benchmark's changes)")
    parser.add_argument("--keep", default=None, help="write the study runs' results here (default: a temporary "
                        "folder, removed)")
    parser.add_argument("--out", default=str(ROOT / "results" / "benchmarks"))
    args = parser.parse_args(argv)
    parts = args.parts.split(",")
    load_before = os.getloadavg()[0]
    report = {"machine": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
              "numpy": np.__version__, "load_average_before": load_before}
    t_all = time.perf_counter()
    if "formulation" in parts:
        report["formulation"] = bench_formulation(args.repeat)
    if "codesign" in parts:
        report["codesign"] = bench_codesign()
    if "front" in parts:
        report["front"] = bench_front(args.dense_levels)
    if "studies" in parts:
        report["studies"] = bench_studies([s for s in args.studies.split(",") if s], args.keep, args.baseline)
        report["baseline_commit"] = args.baseline
    report["load_average_after"] = os.getloadavg()[0]
    report["wall_time_s"] = time.perf_counter() - t_all
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_fronts.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    lines = _markdown(report, args)
    (out / "bench_fronts.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _fmt(v, spec=".3g"):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def _markdown(report, args):
    lines = ["# Benchmark: co-design, fronts and studies", "",
             f"Machine: {report['machine']}, {report['cpus']} CPUs, Python {report['python']}, numpy "
             f"{report['numpy']}, one BLAS thread; load average {report['load_average_before']:.2f} before and "
             f"{report['load_average_after']:.2f} after (the machine is shared: absolute times are noisy, the "
             f"alternatives of a table ran in one process, one after the other). Command: "
             f"`python benchmarks/bench_fronts.py --parts {args.parts}`; {report['wall_time_s']:.0f} s in all.", ""]
    if "formulation" in report:
        lines += ["## Where IPOPT's time goes (studies/codesign.toml, one start from the paper's design)", "",
                  f"Fastest of {args.repeat} alternated rounds. Seconds over the whole solve (all exchange rounds).",
                  "", "| graph | build (s) | solve (s) | iterations (per IPOPT call) | ms / iteration | Hessian | "
                  "Jacobian | constraints | objective | IPOPT's own | exact checks | objective |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in report["formulation"]:
            lines.append(f"| {r['formulation']} | {r['build_s']:.2f} | {r['solve_s']:.2f} | {r['iterations']} "
                         f"({'+'.join(str(i) for i in r['iterations_per_call'])}) | {r['ms_per_iteration']:.1f} | "
                         f"{r['hessian_s']:.2f} | {r['jacobian_s']:.2f} | {r['constraints_s']:.2f} | "
                         f"{r['objective_s']:.3f} | {r['ipopt_own_s']:.2f} | {r['exact_checks_s']:.2f} | "
                         f"{r['objective']:.10g} |")
        a, b = report["formulation"]
        lines += ["", f"Solve {a['solve_s'] / b['solve_s']:.2f}x faster, "
                  f"{a['ms_per_iteration'] / max(b['ms_per_iteration'], 1e-300):.2f}x per iteration, "
                  f"Hessian {a['hessian_s'] / max(b['hessian_s'], 1e-300):.2f}x.", ""]
    if "codesign" in report:
        lines += ["## studies/codesign.toml (goal: 10 s)", "",
                  "| variant | wall (s) | starts | iterations | exchange rounds | Hessian (s) | exact checks (s) | "
                  "best objective |", "|---|---|---|---|---|---|---|---|"]
        for r in report["codesign"]:
            lines.append(f"| {r['variant']} | {r['wall_time_s']:.2f} | {r['starts']} | {r['iterations']} | "
                         f"{r['exchange_rounds']} | {r['hessian_s']:.2f} | {r['exact_checks_s']:.2f} | "
                         f"{_fmt(r['best_objective'], '.10g')} |")
        lines.append("")
    if "front" in report:
        f = report["front"]
        lines += ["## pareto_isolation_gain_margin's problem: epsilon-constraint (IPOPT) against NSGA-II", "",
                  f"Hypervolume of the minimised objectives (isolation peak, -gain margin), one reference point "
                  f"for every row: {f['reference_point_natural_units']} (natural units; the study's rule on the "
                  "before front).", "",
                  "| method | hypervolume | wall (s) | evaluations | IPOPT iterations | levels feasible |",
                  "|---|---|---|---|---|---|"]
        for r in f["rows"]:
            lv = "-" if r["levels"] is None else f"{r['feasible_levels']} of {r['levels']}"
            lines.append(f"| {r['method']} | {r['hypervolume']:.5g} | {r['wall_time_s']:.2f} | {r['evaluations']} | "
                         f"{_fmt(r.get('ipopt_iterations'), 'd')} | {lv} |")
        lines += ["", f"NSGA-II's final hypervolume {f['nsga2_final_hypervolume']:.5g} "
                  f"(reached at {_fmt(f['nsga2_time_to_its_final_hypervolume_s'], '.2f')} s); the dense IPOPT front "
                  f"reaches it at {_fmt(f['ipopt_time_to_nsga2_hypervolume_s'], '.2f')} s "
                  "('-': not within its levels).", "",
                  "Hypervolume against wall time (s):", "", "| t (s), IPOPT dense | HV | t (s), NSGA-II | HV |",
                  "|---|---|---|---|"]
        a, b = f["dense_ipopt_trace"], f["nsga2_trace"]
        step_a, step_b = max(len(a) // 12, 1), max(len(b) // 12, 1)
        ta, tb = a[::step_a] + a[-1:], b[::step_b] + b[-1:]
        for i in range(max(len(ta), len(tb))):
            x = ta[i] if i < len(ta) else (None, None)
            y = tb[i] if i < len(tb) else (None, None)
            lines.append(f"| {_fmt(x[0], '.2f')} | {_fmt(x[1], '.5g')} | {_fmt(y[0], '.2f')} | {_fmt(y[1], '.5g')} |")
        lines.append("")
    if "studies" in report:
        lines += ["## Study runs (`vipopt run`, this process)", "",
                  f"'before': the wall time in results/<study>/run.json at commit {report.get('baseline_commit')} "
                  "(recorded on this machine, partly under load); 'committed': the run.json in the working tree.", "",
                  "| study | wall (s) | before (s) | committed run.json (s) | IPOPT solves | iterations | exchange rounds | "
                  "verdict |", "|---|---|---|---|---|---|---|---|"]
        for r in report["studies"]:
            p = r.get("solver_profile") or {}
            lines.append(f"| {r['study']} | {r['wall_time_s']:.1f} | {_fmt(r.get('baseline_wall_time_s'), '.0f')} | "
                         f"{_fmt(r['committed_wall_time_s'], '.0f')} | "
                         f"{p.get('solves', '-')} | {p.get('iterations', '-')} | {p.get('exchange_rounds', '-')} | "
                         f"{r['verdict']} |")
        lines.append("")
    return lines


if __name__ == "__main__":
    main()
