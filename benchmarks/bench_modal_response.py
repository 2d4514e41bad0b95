"""The single path on large array models: the verified modal G(jw) against one dense solve per frequency.

Run:  python benchmarks/bench_modal_response.py [--repeat R] [--sizes 3x30,1x100,1x200] [--out results/benchmarks]

From ``vipopt.statespace.MODAL_MIN_STATES`` flexible states, :class:`vipopt.statespace.FlexibleSystem`
evaluates G(jw) from one eigen-decomposition of the flexible realisation (O(states) per
frequency) once it agrees with the dense solve at its check frequencies, and
``vipopt.requirements.evaluate`` shares one FlexibleSystem between the isolation peaks, the
torque deviations and the attitude loop (whose modal plant reuses the same decomposition).
Three variants of ``evaluate(design)`` run in this process, alternated, one BLAS thread, on
bench_model_size.sized_design models:

- ``dense``: a dense solve per frequency everywhere (MODAL_MIN_STATES raised above the model);
- ``modal loop plant``: the previous code, the loop plant modal and G dense (the FlexibleSystem's
  modal G refused);
- ``modal``: the code as it is.

Every variant's requirement values are compared with the dense one's. Then ``vipopt check`` on
the same design, written to a design file, is timed as a whole process (import, read, evaluate,
print). With a sampled law (``--sampled-sizes``), the coupled loop's ZOH plant is timed three
ways: the previous whole-grid dense solve, the block-by-block dense solve and the verified modal
form. Writes ``bench_modal_response.md`` and ``.json``. Not a timed test.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

VARIANTS = ("dense", "modal loop plant", "modal")


def _evaluate(design, variant):
    import vipopt.statespace as statespace
    from vipopt.requirements import evaluate

    saved = statespace.MODAL_MIN_STATES, statespace.FlexibleSystem._verified_modal
    try:
        if variant == "dense":
            statespace.MODAL_MIN_STATES = 10 ** 9
        elif variant == "modal loop plant":
            statespace.FlexibleSystem._verified_modal = lambda self: False
        t0 = time.perf_counter()
        ev = evaluate(design)
        return time.perf_counter() - t0, ev
    finally:
        statespace.MODAL_MIN_STATES, statespace.FlexibleSystem._verified_modal = saved


SAMPLED_VARIANTS = ("whole-grid dense", "block dense", "modal")


def _whole_grid(zm1, Phi, Gam, C):
    """The previous sampled plant: every frequency's matrix built at once, then solved."""
    n = Phi.shape[0]
    return C @ np.linalg.solve(zm1[:, None, None] * np.eye(n) - (Phi - np.eye(n)),
                               np.broadcast_to(Gam, (len(zm1),) + Gam.shape))


def _evaluate_sampled(design, variant):
    import vipopt.margins as margins
    from vipopt.requirements import evaluate

    saved = margins._dense_sampled, margins.AttitudeLoop._sampled_flexible_plant
    try:
        if variant != "modal":
            plant = margins._dense_sampled if variant == "block dense" else _whole_grid
            margins.AttitudeLoop._sampled_flexible_plant = lambda self, zm1: plant(zm1, *self._sampled_flexible)
        if variant == "whole-grid dense":
            margins._dense_sampled = _whole_grid
        t0 = time.perf_counter()
        ev = evaluate(design)
        return time.perf_counter() - t0, ev
    finally:
        margins._dense_sampled, margins.AttitudeLoop._sampled_flexible_plant = saved


def _values(ev):
    return {r.name: r.value for r in ev.requirements}


def main(argv=None):
    from bench_model_size import flexible_states, sized_design

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=2, help="rounds of the three variants, fastest kept (default 2)")
    parser.add_argument("--sizes", default="3x30,1x100,1x200")
    parser.add_argument("--sampled-sizes", default="3x30", help="models evaluated with a sampled law (T = 10 ms)")
    parser.add_argument("--out", default=str(ROOT / "results" / "benchmarks"))
    args = parser.parse_args(argv)
    from vipopt.design_io import design_to_toml

    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    load_before = os.getloadavg()
    t_all = time.perf_counter()
    rows = []
    for arrays, m in sizes:
        design, _ = sized_design(arrays, m)
        best = dict.fromkeys(VARIANTS, math.inf)
        values = {}
        for _ in range(max(args.repeat, 1)):
            for v in VARIANTS:
                dt, ev = _evaluate(design, v)
                best[v] = min(best[v], dt)
                values[v] = _values(ev)
        ref = values["dense"]
        worst = {}
        for v in VARIANTS[1:]:
            errs = []
            for name, x in values[v].items():
                y = ref[name]
                if math.isinf(x) or math.isinf(y):
                    errs.append(0.0 if x == y else math.inf)
                else:
                    errs.append(abs(x - y) / max(abs(y), 1e-12))
            worst[v] = max(errs)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "design.toml"
            path.write_text(design_to_toml(design))
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "vipopt", "check", str(path)], capture_output=True, text=True,
                                  cwd=ROOT)
            check_s = time.perf_counter() - t0
        row = {"model": f"{arrays} x {m}", "states": flexible_states(arrays, m), "seconds": best,
               "largest_relative_difference_from_dense": worst, "vipopt_check_s": check_s,
               "vipopt_check_exit": proc.returncode}
        rows.append(row)
        print(row, flush=True)
    sampled_rows = []
    for arrays, m in [tuple(int(v) for v in x.split("x")) for x in args.sampled_sizes.split(",") if x]:
        import dataclasses

        design, _ = sized_design(arrays, m)
        design = design.replace(controller=dataclasses.replace(design.controller, control_period_s=0.01))
        best = dict.fromkeys(SAMPLED_VARIANTS, math.inf)
        values = {}
        for v in SAMPLED_VARIANTS:                 # the whole grid takes a minute: one round
            dt, ev = _evaluate_sampled(design, v)
            best[v] = min(best[v], dt)
            values[v] = _values(ev)
        ref = values["whole-grid dense"]
        worst = {v: max((0.0 if x == ref[k] else abs(x - ref[k]) / max(abs(ref[k]), 1e-12))
                        for k, x in values[v].items()) for v in SAMPLED_VARIANTS[1:]}
        row = {"model": f"{arrays} x {m}", "states": flexible_states(arrays, m), "control_period_s": 0.01,
               "seconds": best, "largest_relative_difference_from_whole_grid": worst}
        sampled_rows.append(row)
        print(row, flush=True)
    report = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "blas_threads": 1, "load_average": [list(load_before), list(os.getloadavg())]},
        "repeat": args.repeat, "total_s": time.perf_counter() - t_all, "rows": rows, "sampled_rows": sampled_rows,
        "goals": {"vipopt_check_s": {"3 x 30": 5.0, "1 x 200": 20.0}},
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_modal_response.json").write_text(json.dumps(report, indent=2) + "\n")
    la0, la1 = report["machine"]["load_average"]
    lines = [
        "# Benchmark: the single path on large array models, modal G(jw) against dense solves",
        "",
        (f"Machine: {report['machine']['platform']}, {report['machine']['cpus']} CPUs, Python "
         f"{report['machine']['python']}, numpy {report['machine']['numpy']}, one BLAS thread; load average (1, 5, "
         f"15 min) {la0[0]:.2f}, {la0[1]:.2f}, {la0[2]:.2f} before and {la1[0]:.2f}, {la1[1]:.2f}, {la1[2]:.2f} after "
         f"(other processes share the machine). Command: `python benchmarks/bench_modal_response.py`; "
         f"`evaluate(design)` fastest of {args.repeat} alternated rounds; total {report['total_s']:.0f} s."),
        "",
        "Models: bench_model_size.sized_design (the paper's design, every array or the first carrying m modes).",
        "",
        "| model | states | dense (s) | modal loop plant, G dense (s) | modal (s) | speed-up over the previous code | "
        "largest relative difference from dense: previous / modal | `vipopt check` wall (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["seconds"]
        d = r["largest_relative_difference_from_dense"]
        lines.append(f"| {r['model']} | {r['states']} | {s['dense']:.2f} | {s['modal loop plant']:.2f} | {s['modal']:.2f} | "
                     f"{s['modal loop plant'] / s['modal']:.2f}x | {d['modal loop plant']:.1e} / {d['modal']:.1e} | "
                     f"{r['vipopt_check_s']:.1f} (exit {r['vipopt_check_exit']}) |")
    if sampled_rows:
        lines += [
            "",
            "With a sampled law (T = 10 ms, the coupled loop): the flexible part's ZOH plant C (zI - Phi_f)^-1 Gamma_f "
            "at every frequency of the margins' grids. The previous code built the whole grid's matrices at once; "
            "the block form solves FlexibleSystem.FREQUENCY_BLOCK at a time (bit for bit the same); the modal form "
            "takes the ZOH from the flexible realisation's eigen-decomposition, once verified (one round each):",
            "",
            "| model | states | whole-grid dense (s) | block dense (s) | modal (s) | speed-up over the previous code | "
            "largest relative difference from it: block / modal |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in sampled_rows:
            s_, d_ = r["seconds"], r["largest_relative_difference_from_whole_grid"]
            lines.append(f"| {r['model']} | {r['states']} | {s_['whole-grid dense']:.2f} | {s_['block dense']:.2f} | "
                         f"{s_['modal']:.2f} | {s_['whole-grid dense'] / s_['modal']:.1f}x | "
                         f"{d_['block dense']:.1e} / {d_['modal']:.1e} |")
    lines += [
        "",
        "Goals (issue 16): `vipopt check` under 5 s at 3 x 30 and under 20 s at 1 x 200 (the wall time above, a "
        "whole process: import, read, evaluate, print). The exit code is the design's verdict (1: a requirement "
        "fails), not an error.",
        "",
        ("What is left at 1 x 200 is the exact certification: the Hamiltonian eigenvalue problems of the isolation "
         "peaks and torque deviations (band level sets, 824 x 824) and the margins' generalised eigenvalue problems "
         "(one per axis), each O(states^3); the frequency responses themselves are now O(states) per frequency."),
        "",
    ]
    (out / "bench_modal_response.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
