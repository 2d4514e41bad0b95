"""What three-parameter struts cost on the batched path: two-parameter struts (the paper's)
against three-parameter ones, with the series stiffness fixed and varied per design, and the
single-design path's time for each model.

Run:  python benchmarks/bench_strut_models.py [--designs N] [--repeat R] [--out results/benchmarks]

Every variant evaluates the full requirement set (:func:`vipopt.batch.evaluate_batch`) of the
same N designs around the paper's (strut stiffness and damping, array fundamental and damping),
in this process, one BLAS thread, the variants alternated round by round and the fastest of R
rounds kept. The figure is each variant's time per design over the two-parameter one. A
three-parameter strut adds one state per strut (30 -> 36 flexible states, 36 -> 42 in the
closed loop with the PID) to every eigen-decomposition; what that costs against the rest of the
evaluation (grids, refinements), and against the single path, is what this measures.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _inputs(n, seed, series=False):
    from vipopt.batch import BatchInputs

    rng = np.random.default_rng(seed)
    k = np.repeat(10 ** rng.uniform(4.9, 5.5, (n, 1)), 6, axis=1)
    c = np.repeat(10 ** rng.uniform(2.6, 3.3, (n, 1)), 6, axis=1)
    extra = {"series_stiffness_n_per_m": np.repeat(10 ** rng.uniform(5.0, 6.0, (n, 1)), 6, axis=1)} if series else {}
    return BatchInputs(k, c, rng.uniform(0.8, 1.5, n), 10 ** rng.uniform(-2.5, -1.5, n), **extra)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", type=int, default=512)
    parser.add_argument("--repeat", type=int, default=5, help="rounds, fastest kept (default 5)")
    parser.add_argument("--single", type=int, default=8, help="designs timed on the single path (default 8)")
    parser.add_argument("--out", default="results/benchmarks")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    from vipopt.batch import evaluate_batch
    from vipopt.design import paper_design
    from vipopt.requirements import evaluate

    two = paper_design()
    three = two.replace(struts=dataclasses.replace(two.struts, model="three_parameter", series_stiffness_n_per_m=3e5))
    variants = [
        ("two-parameter struts (paper)", two, False),
        ("three-parameter struts, k_s = 300 kN/m", three, False),
        ("three-parameter struts, k_s per design (100 kN/m to 1 MN/m)", three, True),
    ]
    inputs = {False: _inputs(args.designs, args.seed), True: _inputs(args.designs, args.seed, series=True)}
    for _, d, s in variants:                                   # warm-up
        evaluate_batch(d, _inputs(16, 1, s))
    load_before = os.getloadavg()[0]
    best = [math.inf] * len(variants)
    feasible = [0] * len(variants)
    single = [math.inf] * 2
    for _ in range(max(args.repeat, 1)):
        for i, (_, d, s) in enumerate(variants):
            t0 = time.perf_counter()
            res = evaluate_batch(d, inputs[s])
            best[i] = min(best[i], time.perf_counter() - t0)
            feasible[i] = int(res.feasible.sum())
        for j, d in enumerate((two, three)):
            sub = inputs[False].take(np.arange(args.single))
            t0 = time.perf_counter()
            for r in range(args.single):
                evaluate(sub.design(d, r))
            single[j] = min(single[j], (time.perf_counter() - t0) / args.single)
    load_after = os.getloadavg()[0]
    ms = [1e3 * t / args.designs for t in best]
    report = {"machine": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
              "numpy": np.__version__, "load_average_before": load_before, "load_average_after": load_after,
              "designs": args.designs, "repeat": args.repeat,
              "variants": [{"variant": name, "wall_time_s": t, "ms_per_design": m,
                            "relative_to_two_parameter": t / best[0], "feasible_designs": f}
                           for (name, _, _), t, m, f in zip(variants, best, ms, feasible)],
              "single_path_ms_per_design": {"two_parameter": 1e3 * single[0], "three_parameter": 1e3 * single[1]}}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_strut_models.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# Benchmark: three-parameter struts on the batched path", "",
             f"Machine: {report['machine']}, {report['cpus']} CPUs, Python {report['python']}, numpy "
             f"{report['numpy']}, one BLAS thread; load average {load_before:.2f} before and {load_after:.2f} after. "
             f"Command: `python benchmarks/bench_strut_models.py`; {args.designs} designs around the paper's, the "
             f"variants alternated, fastest of {args.repeat} rounds each.", "",
             "| variant | wall time (s) | ms per design | designs/s | relative to two-parameter | feasible |",
             "|---|---|---|---|---|---|"]
    for v in report["variants"]:
        lines.append(f"| {v['variant']} | {v['wall_time_s']:.3f} | {v['ms_per_design']:.3f} | "
                     f"{1e3 / v['ms_per_design']:.0f} | {v['relative_to_two_parameter']:.2f}x | "
                     f"{v['feasible_designs']} |")
    sp = report["single_path_ms_per_design"]
    lines += ["", f"Single-design path (`vipopt.requirements.evaluate`, fastest of {args.repeat} rounds of "
              f"{args.single} designs): {sp['two_parameter']:.1f} ms per two-parameter design, "
              f"{sp['three_parameter']:.1f} ms per three-parameter one "
              f"({sp['three_parameter'] / sp['two_parameter']:.2f}x); the batched path is "
              f"{sp['three_parameter'] / ms[1]:.0f}x faster than it for three-parameter struts.", "",
              "Every variant computes the same exact requirement set (isolation and torque-band extrema, margins, "
              "closed-loop stability).", ""]
    (out / "bench_strut_models.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
