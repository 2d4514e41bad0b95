"""What the three evaluation paths cost against the size of the array model (issue 16, item 3).

Run:  python benchmarks/bench_model_size.py [--cap S] [--designs N] [--repeat R] [--out results/benchmarks]

Model sizes: the paper's design with its three arrays carrying m = 3, 6, 12, 24, 30 modes each,
and with one array (the first) carrying 50, 100, 200 modes. Each array is replaced by
``dataclasses.replace(a, frequencies_hz=f, damping_ratio=np.full(m, zeta0), mode_kinds=None)``:
a :class:`vipopt.design.SolarArray` does not derive its frequencies (it takes them as given and
derives only the mode shapes, P_f and H_f, from the uniform cantilever, with the default kinds
bending, torsion, bending, ...), and the cantilever's own frequencies (bending ~ beta_n^2,
torsion ~ 2n - 1) pass the design's 1000 Hz limit only up to about 30 modes, so the paper's
[1.02, 4.86, 6.35] Hz are extended geometrically from the third mode on (ratio 1.12 for up to
30 modes, top mode 135 Hz; 1.025 for 50 to 200 modes, top mode 820 Hz).

For each size, in this process's forked children (one BLAS thread), sizes in order of states:

1. the single-design path, ``vipopt.requirements.evaluate(design)`` (s; fastest of R calls while
   a call takes under 5 s, one call above);
2. the batched path, ``vipopt.batch.evaluate_batch(design, inputs)`` over N designs around the
   base (strut stiffness and damping, array fundamental and damping, as bench_strut_models.py
   builds them), after a 4-design warm-up (ms per design, fastest of R rounds);
3. IPOPT: ``CoDesignProblem(design, [k, c, array damping ratio]).solve()``, the constructor's
   wall time and its ``build_time_s``, the solve's wall time, iterations and time per iteration.

The reduced model (``[reduction]`` with its defaults: modes below 2 x the highest frequency that
matters, 12.4 Hz here, the isolator's highest suspension mode, plus modes above it with at least
1 % participation; :mod:`vipopt.reduction`) is measured on the same three paths
(``single_reduced``, ``batched_reduced``, ``ipopt_reduced``; the reduction's own time included in
the single path, not in the others) wherever it drops a mode; where it drops none it is the full
model. Its error is verified, not estimated: the reduced single path's requirement values against
the full single path's (largest relative error and whether the verdict agrees), and the reduced
IPOPT optimum lifted back to the full model and evaluated there (:func:`vipopt.reduction.lift_design`).
Two sizes whose reduced models are identical (3 x 24 and 3 x 30 keep the same 15 modes per array,
1 x 100 and 1 x 200 the same 58) share one IPOPT measurement, recorded as such.

Every measurement runs in a child with a wall-clock cap: a child over the cap is killed and the
measurement, and that path at every larger size, is recorded as "not measured (over S s)". A
crash in vipopt is recorded with its message.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing as mp  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SIZES = [(3, 3), (3, 6), (3, 12), (3, 24), (3, 30), (1, 50), (1, 100), (1, 200)]
FULL_PATHS = ("single", "batched", "ipopt")
PATHS = FULL_PATHS + tuple(p + "_reduced" for p in FULL_PATHS)
GOALS = [  # (path, arrays, modes, seconds, label)
    ("batched", 3, 30, 1 / 300, "batched >= 300 designs/s at 3 x 30"),
    ("single", 3, 30, 5.0, "`vipopt check` < 5 s at 3 x 30"),
    ("single", 1, 200, 20.0, "`vipopt check` < 20 s at 1 x 200"),
]


def frequencies(m):
    base = np.array([1.02, 4.86, 6.35])
    if m <= 3:
        return base[:m].copy()
    ratio = 1.12 if m <= 30 else 1.025
    return np.concatenate([base, 6.35 * ratio ** np.arange(1, m - 2)])


def sized_design(arrays, m):
    from vipopt.design import paper_design

    d = paper_design()
    zeta0 = float(np.asarray(d.arrays[0].damping_ratio)[0])
    f = frequencies(m)
    new = [dataclasses.replace(a, frequencies_hz=f, damping_ratio=np.full(m, zeta0), mode_kinds=None)
           for a in d.arrays[:arrays]]
    return d.replace(arrays=tuple(new)), f


def flexible_states(arrays, m):
    """2 x (array modes + the isolator's 6 deflection DOF), as bench_strut_models counts (30 for the paper)."""
    return 2 * (arrays * m + 6)


def _inputs(n, seed):
    from vipopt.batch import BatchInputs

    rng = np.random.default_rng(seed)
    k = np.repeat(10 ** rng.uniform(4.9, 5.5, (n, 1)), 6, axis=1)
    c = np.repeat(10 ** rng.uniform(2.6, 3.3, (n, 1)), 6, axis=1)
    return BatchInputs(k, c, rng.uniform(0.8, 1.5, n), 10 ** rng.uniform(-2.5, -1.5, n))


def reduced_design(arrays, m):
    """The sized design's reduced copy (:func:`vipopt.reduction.reduce_design`, default rule)."""
    from vipopt.design import ModalReduction
    from vipopt.reduction import reduce_design

    design, _ = sized_design(arrays, m)
    return reduce_design(design.replace(reduction=ModalReduction()))


def _values(requirements):
    return {r.name: (float(r.value) if math.isfinite(r.value) else None) for r in requirements}


def _measure(path, arrays, m, args):
    design, _ = sized_design(arrays, m)
    reduced = None
    if path.endswith("_reduced"):
        t0 = time.perf_counter()
        reduced = reduced_design(arrays, m)
        reduce_s = time.perf_counter() - t0
        design = reduced.design
        path = path[: -len("_reduced")]
    if path == "single":
        from vipopt.requirements import evaluate

        best, calls = math.inf, 0
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            ev = evaluate(design)
            best = min(best, time.perf_counter() - t0)
            calls += 1
            if best > 5.0:
                break
        out = {"seconds": best, "calls": calls, "values": _values(ev.requirements), "feasible": bool(ev.feasible),
               "passed": {r.name: bool(r.passed) for r in ev.requirements}}
        if reduced is not None:
            out.update(reduce_s=reduce_s, seconds_with_reduction=best + reduce_s)
        return out
    if path == "ipopt_verify":  # an optimum found on an identical reduced model, re-checked on this full model
        from vipopt.reduction import lift_design, requirement_errors
        from vipopt.requirements import evaluate

        v = args.point
        point = design.with_struts(v["strut_stiffness_n_per_m"], v["strut_damping_n_s_per_m"]).with_arrays(
            damping_ratio=float(np.ravel(v["array_damping_ratio"])[0]))
        t0 = time.perf_counter()
        err = requirement_errors(evaluate(point), evaluate(lift_design(reduced, point)))
        out = {k: err[k] for k in ("reduced_feasible", "full_feasible", "verdict_agrees", "max_relative_error",
                                   "max_relative_error_requirement")}
        out["wall_time_s"] = time.perf_counter() - t0
        return out
    if path == "batched":
        from vipopt.batch import evaluate_batch

        evaluate_batch(design, _inputs(4, 1))
        inputs = _inputs(args.designs, args.seed)
        best, feasible = math.inf, 0
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            res = evaluate_batch(design, inputs)
            best = min(best, time.perf_counter() - t0)
            feasible = int(np.asarray(res.feasible).sum())
        return {"seconds": best, "ms_per_design": 1e3 * best / args.designs, "designs": args.designs,
                "feasible_designs": feasible}
    from vipopt.optimize import CoDesignProblem, DesignVariable

    t0 = time.perf_counter()
    problem = CoDesignProblem(design, [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6),
                                       DesignVariable("strut_damping_n_s_per_m", 50, 5e3),
                                       DesignVariable("array_damping_ratio", 1e-3, 0.05)])
    constructor = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = problem.solve()
    solve = time.perf_counter() - t0
    it = int(res.iterations)
    out = {"build_time_s": float(problem.build_time_s), "constructor_s": constructor, "solve_s": solve,
           "iterations": it, "s_per_iteration": solve / it if it else None, "success": bool(res.success),
           "objective": float(res.objective) if getattr(res, "objective", None) is not None else None}
    out["values"] = {k: np.asarray(v, float).tolist() for k, v in res.values.items()}
    if reduced is not None and res.design is not None:  # the optimum, re-checked on the full model
        from types import SimpleNamespace

        from vipopt.reduction import lift_design, requirement_errors
        from vipopt.requirements import evaluate

        t0 = time.perf_counter()
        full = evaluate(lift_design(reduced, res.design))
        err = requirement_errors(SimpleNamespace(requirements=res.requirements, feasible=res.feasible), full)
        out["verification"] = {k: err[k] for k in ("reduced_feasible", "full_feasible", "verdict_agrees",
                                                   "max_relative_error", "max_relative_error_requirement")}
        out["verification"]["wall_time_s"] = time.perf_counter() - t0
    return out


def _child(conn, path, arrays, m, args):
    try:
        conn.send(("ok", _measure(path, arrays, m, args)))
    except Exception as exc:  # a crash in vipopt is recorded, not raised
        conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=3)))
    conn.close()


def run_capped(path, arrays, m, args):
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, path, arrays, m, args))
    t0 = time.perf_counter()
    proc.start()
    send.close()
    ready = recv.poll(args.cap)
    wall = time.perf_counter() - t0
    if not ready:
        proc.kill()                        # only the child this function started
        proc.join()
        return {"status": "over_cap", "wall_s": wall}
    try:
        msg = recv.recv()
    except EOFError:
        msg = ("error", f"child died (exit code {proc.exitcode})", "")
    proc.join()
    if msg[0] == "ok":
        return {"status": "ok", "wall_s": wall, **msg[1]}
    return {"status": "error", "wall_s": wall, "error": msg[1], "traceback": msg[2]}


def slope(xs, ys):
    pts = [(x, y) for x, y in zip(xs, ys) if y is not None and y > 0]
    if len(pts) < 2:
        return None
    x, y = np.log(np.array(pts, float)).T
    return float(np.polyfit(x, y, 1)[0])


def verified_error(row):
    """The reduced single path's requirement values against the full single path's."""
    full, red = row.get("single", {}), row.get("single_reduced", {})
    if red.get("status") == "same_as_full":
        return {"max_relative_error": 0.0, "requirement": None, "verdict_agrees": True, "exact": True}
    if full.get("status") != "ok" or red.get("status") != "ok":
        return None
    worst, name = 0.0, None
    for k, vf in full["values"].items():
        vr = red["values"].get(k)
        if vf is None or vr is None:
            if vf != vr:
                worst, name = math.inf, k
            continue
        e = abs(vr - vf) / abs(vf) if vf else abs(vr - vf)
        if e > worst:
            worst, name = e, k
    changed = [k for k in full["passed"] if full["passed"][k] != red["passed"].get(k)]
    return {"max_relative_error": worst, "requirement": name, "verdict_agrees": full["feasible"] == red["feasible"],
            "requirements_with_changed_verdict": changed}


def ipopt_error(row):
    r = row.get("ipopt_reduced", {})
    if r.get("status") == "same_as_full":
        return {"max_relative_error": 0.0, "requirement": None, "verdict_agrees": True, "exact": True}
    v = r.get("verification") if r.get("status") == "ok" else None
    return None if v is None else {"max_relative_error": v["max_relative_error"],
                                   "requirement": v["max_relative_error_requirement"],
                                   "verdict_agrees": v["verdict_agrees"]}


def error_text(e):
    if e is None:
        return "-"
    if e.get("exact"):
        return "exact (no mode dropped)"
    rel = e["max_relative_error"]
    return (f"{rel:.1e} ({e['requirement']}), verdict " + ("agrees" if e["verdict_agrees"] else "CHANGES")
            if rel is not None else "verdict " + ("agrees" if e["verdict_agrees"] else "CHANGES"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cap", type=float, default=240.0, help="wall-clock cap per measurement, s (default 240)")
    parser.add_argument("--designs", type=int, default=32, help="designs on the batched path (default 32)")
    parser.add_argument("--repeat", type=int, default=3, help="rounds, fastest kept (default 3)")
    parser.add_argument("--out", default="results/benchmarks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--paths", default=",".join(PATHS))
    parser.add_argument("--sizes", default="", help="e.g. 3x3,1x50 (default all)")
    parser.add_argument("--rows-from", default="", help="a bench_model_size.json whose rows to report again "
                        "instead of measuring")
    parser.add_argument("--merge-from", default="", help="comma-separated bench_model_size.json files of runs "
                        "with a larger cap: their measurements fill the entries the main run did not measure")
    args = parser.parse_args(argv)

    import vipopt.batch  # noqa: F401  (imported once here, inherited by the forked children)
    from vipopt.arrays import array_modal_matrices
    import vipopt.optimize  # noqa: F401
    import vipopt.requirements  # noqa: F401

    paths = [p for p in args.paths.split(",") if p]
    chosen = SIZES if not args.sizes else [tuple(int(v) for v in t.split("x")) for t in args.sizes.split(",")]
    sizes = sorted(chosen, key=lambda s: flexible_states(*s))
    load_before = os.getloadavg()
    t_start = time.perf_counter()
    rows, over, solved = [], {p: None for p in paths}, {}
    if args.rows_from:  # report a finished run again (with --merge-from), measuring nothing
        old = json.loads(Path(args.rows_from).read_text())
        rows, sizes = old["rows"], []
        load_before, args.cap, args.designs, args.repeat = old["load_average_before"], old["cap_s"], old["designs"], \
            old["repeat"]
    for arrays, m in sizes:
        _, f = sized_design(arrays, m)
        row = {"model": f"{arrays} x {m}", "arrays": arrays, "modes_per_array": m, "modes": arrays * m,
               "flexible_states": flexible_states(arrays, m), "top_frequency_hz": float(f[-1])}
        red = reduced_design(arrays, m)
        sel = red.to_json_dict()
        kept = sel["modes_reduced"]
        row["reduction"] = {"modes_kept": kept, "kept_per_array": [a["kept"] for a in sel["arrays"]],
                            "flexible_states": 2 * (kept + 6), "cutoff_hz": sel["cutoff_hz"],
                            "band_max_hz": sel["band_max_hz"], "band_max_source": sel["band_max_source"],
                            "estimated_relative_apparent_mass_error": max(
                                sel["estimated_error_at_band_max"]["relative"].values())}
        key = tuple((tuple(a.frequencies_hz), *(x.tobytes() for x in array_modal_matrices(a)))
                    for a in red.design.arrays)
        for p in paths:
            if p.endswith("_reduced") and not any(red.dropped):
                row[p] = {"status": "same_as_full", "reason": "the reduction drops no mode"}
            elif p == "ipopt_reduced" and key in solved:  # the same reduced model: one IPOPT run serves both
                prev = solved[key]
                check = run_capped("ipopt_verify_reduced", arrays, m, argparse.Namespace(**{**vars(args),
                                                                                          "point": prev[p]["values"]}))
                row[p] = {**prev[p], "same_reduced_model_as": prev["model"],
                          "verification": ({k: v for k, v in check.items() if k not in ("status", "wall_s")}
                                           if check["status"] == "ok" else None),
                          "verification_status": check["status"]}
            elif over[p] is not None:
                row[p] = {"status": "skipped", "reason": f"over the cap at {over[p]}"}
            else:
                row[p] = run_capped(p, arrays, m, args)
                if row[p]["status"] == "over_cap":
                    over[p] = row["model"]
            print(f"{row['model']:>8} {p:>8}: {json.dumps({k: v for k, v in row[p].items() if k not in ('traceback', 'values', 'passed')})}",
                  flush=True)
        row["verified_error"] = verified_error(row)
        if any(red.dropped) and row.get("ipopt_reduced", {}).get("status") == "ok":
            solved.setdefault(key, row)
        rows.append(row)
    total = time.perf_counter() - t_start
    load_after = os.getloadavg()
    if args.rows_from:
        total, load_after = old["total_wall_s"], old["load_average_after"]
    merged = []
    for name in [n for n in args.merge_from.split(",") if n]:
        other = json.loads(Path(name).read_text())
        by_model = {r["model"]: r for r in other["rows"]}
        for r in rows:
            o = by_model.get(r["model"], {})
            for p in PATHS:
                if p in o and o[p].get("status") == "ok" and r.get(p, {}).get("status") not in ("ok", "same_as_full"):
                    r[p] = {**o[p], "merged_from": f"a run with cap {other['cap_s']:.0f} s (total {other['total_wall_s']:.0f} s, "
                                                   f"load {', '.join(f'{x:.2f}' for x in other['load_average_before'])})"}
                    merged.append(f"{r['model']} {p}: {r[p]['merged_from']}")
            r["verified_error"] = verified_error(r)

    def val(row, p, key):
        r = row.get(p, {})
        if r.get("status") == "same_as_full":
            r = row.get(p[: -len("_reduced")], {})
        return r.get(key) if r.get("status") == "ok" else None

    def ms(row, p):
        v = val(row, p, "ms_per_design")
        return None if v is None else 1e-3 * v

    states = [r["flexible_states"] for r in rows]
    series = {}
    for suffix, label in (("", "full"), ("_reduced", "reduced")):
        series.update({
            f"single path, {label} (s per design)": [val(r, "single" + suffix, "seconds") for r in rows],
            f"batched path, {label} (s per design)": [ms(r, "batched" + suffix) for r in rows],
            f"IPOPT solve, {label} (s)": [val(r, "ipopt" + suffix, "solve_s") for r in rows],
            f"IPOPT s per iteration, {label}": [val(r, "ipopt" + suffix, "s_per_iteration") for r in rows],
        })
    states_red = [r["reduction"]["flexible_states"] for r in rows]

    def xs(k):  # a reduced series' slope is against the reduced model's own states
        return states_red if ", reduced" in k else states

    slopes = {k: slope(xs(k), v) for k, v in series.items()}
    # the reduced models of the largest sizes repeat (102, 102, 128, 128 states): no slope over them alone
    top = {k: None if ", reduced" in k else slope(xs(k)[-4:], v[-4:]) for k, v in series.items()}
    report = {"machine": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
              "numpy": np.__version__, "load_average_before": load_before, "load_average_after": load_after,
              "cap_s": args.cap, "designs": args.designs, "repeat": args.repeat, "total_wall_s": total,
              "frequencies": "given (SolarArray does not derive them): the paper's [1.02, 4.86, 6.35] Hz extended "
                             "geometrically from the third mode, ratio 1.12 up to 30 modes, 1.025 above; mode "
                             "kinds the default (bending, torsion alternating), shapes from the uniform cantilever",
              "rows": rows, "merged": merged, "loglog_slopes_all_sizes": slopes, "loglog_slopes_largest_4_sizes": top}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_model_size.json").write_text(json.dumps(report, indent=2) + "\n")

    def cell(row, p, key, fmt):
        r = row.get(p, {})
        if r.get("status") == "ok":
            v = r.get(key)
            return "-" if v is None else fmt.format(v) + (" (a)" if "merged_from" in r else "")
        if r.get("status") == "over_cap":
            return f"not measured (over {args.cap:.0f} s)"
        if r.get("status") == "skipped":
            return f"not measured (over {args.cap:.0f} s at {r['reason'].rsplit(' at ', 1)[-1]})"
        if r.get("status") == "error":
            return f"crashed: {r['error'][:80]}"
        if r.get("status") == "same_as_full":
            return "= full"
        return "-"

    lines = ["# Benchmark: cost against the array model's size", "",
             f"Machine: {report['machine']}, {report['cpus']} CPUs, Python {report['python']}, numpy "
             f"{report['numpy']}, one BLAS thread; load average (1, 5, 15 min) "
             f"{', '.join(f'{x:.2f}' for x in load_before)} before and {', '.join(f'{x:.2f}' for x in load_after)} "
             f"after. Command: `python benchmarks/bench_model_size.py` (cap {args.cap:.0f} s per measurement, "
             f"{args.designs} designs on the batched path, fastest of {args.repeat}); total {total:.0f} s.", "",
             "Model: the paper's design with every array (3 x m) or the first array only (1 x m) carrying m modes. "
             "Frequencies are given (a `SolarArray` does not derive them; the uniform cantilever's own bending "
             "frequencies pass 1000 Hz beyond about 30 modes): the paper's [1.02, 4.86, 6.35] Hz extended "
             "geometrically from the third mode (ratio 1.12 up to 30 modes, 1.025 above); mode kinds the default "
             "(bending and torsion alternating), P_f and H_f from the cantilever's mode shapes. States: "
             "2 x (modes + 6 isolator DOF).", "",
             "| model | states | top mode (Hz) | single path (s) | batched (ms/design) | IPOPT constructor (s) | "
             "IPOPT build_time_s | IPOPT solve (s) | iterations | s/iteration |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['flexible_states']} | {r['top_frequency_hz']:.0f} | "
                     f"{cell(r, 'single', 'seconds', '{:.2f}')} | {cell(r, 'batched', 'ms_per_design', '{:.2f}')} | "
                     f"{cell(r, 'ipopt', 'constructor_s', '{:.1f}')} | {cell(r, 'ipopt', 'build_time_s', '{:.1f}')} | "
                     f"{cell(r, 'ipopt', 'solve_s', '{:.1f}')} | {cell(r, 'ipopt', 'iterations', '{:d}')} | "
                     f"{cell(r, 'ipopt', 's_per_iteration', '{:.2f}')} |")
    lines += ["", "Reduced model (`[reduction]` defaults: keep modes below 2 x band_max_hz, band_max_hz the "
              "isolator's highest suspension mode with the arrays rigid, plus modes above with participation "
              ">= 0.01; \"= full\" where no mode is dropped). Verified error: the reduced single path's "
              "requirement values against the full single path's (largest relative error, its requirement, "
              "whether the verdict agrees); IPOPT: its optimum lifted to the full model and evaluated there. 3 x 24 "
              "and 3 x 30 keep the same reduced model (15 modes per array), as do 1 x 100 and 1 x 200 (58 modes): "
              "each pair shares one IPOPT solve, and each optimum is re-checked against its own full model.", "",
              "| model | modes kept | states | single (s) | batched (ms/design) | IPOPT solve (s) | iterations | "
              "s/iteration | estimated error (apparent mass, at band edge) | verified error, single | "
              "verified error, IPOPT optimum |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        red = r["reduction"]
        lines.append(f"| {r['model']} | {red['modes_kept']} of {r['modes']} | {red['flexible_states']} | "
                     f"{cell(r, 'single_reduced', 'seconds', '{:.2f}')} | "
                     f"{cell(r, 'batched_reduced', 'ms_per_design', '{:.2f}')} | "
                     f"{cell(r, 'ipopt_reduced', 'solve_s', '{:.1f}')} | {cell(r, 'ipopt_reduced', 'iterations', '{:d}')} | "
                     f"{cell(r, 'ipopt_reduced', 's_per_iteration', '{:.2f}')} | "
                     f"{red['estimated_relative_apparent_mass_error']:.1e} | {error_text(r['verified_error'])} | "
                     f"{error_text(ipopt_error(r))} |")
    if merged:
        lines += ["", "(a) Not measured under this run's cap; measured in a separate run of the same script with a "
                  "larger cap (`--merge-from`), on the same machine:", ""] + [f"- {m}" for m in merged]
    lines += ["", "Log-log slope p of cost ~ states^p (least squares over the measured sizes; "
              "in brackets over the largest four sizes where measured; a reduced series against the reduced "
              "model's own states):", ""]
    for k in series:
        s, t = slopes[k], top[k]
        lines.append(f"- {k}: " + ("-" if s is None else f"{s:.2f}") + ("" if t is None else f" ({t:.2f})"))
    lines += ["", "Goals (issue 16):", ""]
    for p, a, m, goal, label in GOALS:
        r = next((x for x in rows if x["arrays"] == a and x["modes_per_array"] == m), None)
        if r is None:
            continue
        parts = []
        for suffix, name in (("", "full"), ("_reduced", "reduced")):
            v = ms(r, p + suffix) if p == "batched" else val(r, p + suffix, "seconds")
            got = "not measured" if v is None else (f"{1e3 * v:.2f} ms/design" if p == "batched" else f"{v:.1f} s")
            what = name if p == "batched" or not suffix else "reduced evaluation alone"
            parts.append(f"{what} {got}" + ("" if v is None else f" ({v / goal:.2f}x the goal, "
                                                                 f"{'met' if v <= goal else 'not met'})"))
        if p == "single":
            vf, vr = val(r, p, "seconds"), val(r, p + "_reduced", "seconds")
            if vf is not None and vr is not None:
                parts.append(f"`vipopt check` with `[reduction]` (reduced, then the full re-check) {vf + vr:.1f} s")
        lines.append(f"- {label}: " + "; ".join(parts))
    if max(load_before + load_after) > 1.5:
        lines += ["", f"Other jobs shared this {report['cpus']}-core machine during the run (load average up to "
                  f"{max(load_before + load_after):.1f}): the times are those of a busy machine, not a quiet one."]
    lines += ["", "Why the batched path misses its goal at 3 x 30, and the next step: its cost per design grows as "
              "about states^2 (slopes above), not states^3. Every visible lightly damped mode gets its anchor points "
              "(up to 29 around each pole, `vipopt.batch._POLE_OFFSETS`), and every grid point sums over all 2n "
              "poles, so the grids cost (modes x anchors) x poles per channel, beside the two O(states^3) "
              "eigen-decompositions. The reduction halves the modes and cuts the cost 3x. Next: anchor only "
              "the poles whose circle can reach a crossing level (a bound from the rest of the sum), and split each "
              "sum into the poles near the point and a remainder bounded from the far ones."]
    lines += ["", "`vipopt check` of a design with `[reduction]` runs the reduced evaluation and then the full one "
              "(the re-check), so it costs the two single-path figures together; the reduced figure alone is what a "
              "study pays per evaluation before its final re-check."]
    lines.append("")
    (out / "bench_model_size.md").write_text("\n".join(lines))
    print("\n".join(lines))
    plot(out / "bench_model_size.png", states, series, rows, args.cap)


def plot(path, states, series, rows, cap):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    colours = {"single": "C0", "batched": "C1", "IPOPT solve": "C2", "IPOPT s per": "C3"}
    for name, ys in series.items():
        reduced = ", reduced" in name
        colour = next(c for k, c in colours.items() if name.startswith(k))
        pts = [(x, y) for x, y in zip(states, ys) if y is not None]
        if pts:
            ax.plot(*zip(*pts), marker="o", color=colour, ls="--" if reduced else "-",
                    mfc="none" if reduced else colour, label=name)
    for p, a, m, goal, label in GOALS:
        x = next((r["flexible_states"] for r in rows if r["arrays"] == a and r["modes_per_array"] == m), None)
        if x is None:
            continue
        ax.plot([x / 1.25, x * 1.25], [goal, goal], color="k", lw=2.5)
        ax.annotate("goal: " + label.replace("`", ""), (x * 1.3, goal), fontsize=7, va="center")
    ax.axhline(cap, color="grey", ls=":", lw=1)
    ax.annotate(f"cap {cap:.0f} s", (states[0], cap * 1.1), fontsize=7, color="grey")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("flexible states of the full model (2 x (array modes + 6)); reduced: dashed, at its full model")
    ax.set_ylabel("wall time (s)")
    ax.set_title("vipopt cost against the array model's size, full and reduced")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
