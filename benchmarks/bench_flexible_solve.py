"""The single path's frequency-response solve, block by block against the whole grid at once.

Run:  python benchmarks/bench_flexible_solve.py [--repeat R] [--out results/benchmarks]

:meth:`vipopt.statespace.FlexibleSystem._modal` solves (-w^2 M_f + jw C_f + K_f) eta = U_f at
every frequency of a grid. The margins call it on grids of hundreds of frequencies (86 % of the
single path at one array of 100 modes, results/benchmarks/bench_model_size.md). The whole-grid
form built four (n_w, n, n) complex temporaries; the block form writes the real and imaginary
parts of FREQUENCY_BLOCK matrices in place and solves them while they are in cache. Both are
timed here in one process, alternated, one BLAS thread, on the torque columns over a 400-point
grid and on a whole `evaluate` (the block form swapped for the whole-grid one), for growing
array models (bench_model_size.sized_design: the paper's design with m modes per array).
The results must be bit for bit the same: the block form does the same floating-point
operations in the same order.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SIZES = ((3, 3), (3, 12), (3, 30), (1, 100))


def whole_grid(self, w, inputs):
    """The former FlexibleSystem._modal: the whole grid at once."""
    jw = 1j * w[:, None, None]
    Z = -(w[:, None, None] ** 2) * self.Mf + jw * self.Cf + self.Kf
    if self.relaxation is not None:
        Z = Z + self.relaxation.dynamic_stiffness(w)
    rhs = np.broadcast_to(self.Uf[:, inputs], (len(w),) + self.Uf[:, inputs].shape)
    return np.linalg.solve(Z, rhs)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=3, help="rounds, fastest kept (default 3)")
    parser.add_argument("--out", default="results/benchmarks")
    args = parser.parse_args(argv)

    from bench_model_size import sized_design    # the same models as the model-size benchmark
    from vipopt.layout import TORQUE
    from vipopt.requirements import evaluate
    from vipopt.statespace import FlexibleSystem
    from vipopt.structure import build_model

    block_form = FlexibleSystem._modal
    w = 2 * np.pi * np.geomspace(0.05, 200.0, 400)
    load_before = os.getloadavg()[0]
    rows = []
    for arrays, modes in SIZES:
        d, _ = sized_design(arrays, modes)
        fs = FlexibleSystem(build_model(d))
        identical = bool(np.array_equal(block_form(fs, w, TORQUE), whole_grid(fs, w, TORQUE)))
        t = {"block": math.inf, "whole": math.inf, "evaluate_block": math.inf, "evaluate_whole": math.inf}
        for _ in range(max(args.repeat, 1)):
            for name, fn in (("block", block_form), ("whole", whole_grid)):
                t0 = time.perf_counter()
                fn(fs, w, TORQUE)
                t[name] = min(t[name], time.perf_counter() - t0)
            for name, fn in (("evaluate_block", block_form), ("evaluate_whole", whole_grid)):
                FlexibleSystem._modal = fn
                try:
                    t0 = time.perf_counter()
                    ev = evaluate(d)
                    t[name] = min(t[name], time.perf_counter() - t0)
                finally:
                    FlexibleSystem._modal = block_form
                values = [r.value for r in ev.requirements]
                if name == "evaluate_block":
                    block_values = values
                else:
                    same_verdict = values == block_values
        rows.append({"model": f"{arrays} x {modes}", "flexible_dof": fs.Kf.shape[0], "grid_points": len(w),
                     "solve_whole_s": t["whole"], "solve_block_s": t["block"], "solve_speedup": t["whole"] / t["block"],
                     "evaluate_whole_s": t["evaluate_whole"], "evaluate_block_s": t["evaluate_block"],
                     "evaluate_speedup": t["evaluate_whole"] / t["evaluate_block"],
                     "bit_identical_response": identical, "identical_requirement_values": same_verdict})
        print(rows[-1], flush=True)
    load_after = os.getloadavg()[0]
    report = {"machine": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
              "numpy": np.__version__, "load_average_before": load_before, "load_average_after": load_after,
              "repeat": args.repeat, "frequency_block": FlexibleSystem.FREQUENCY_BLOCK, "rows": rows}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_flexible_solve.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = ["# Benchmark: the single path's frequency-response solve, block by block against the whole grid", "",
             f"Machine: {report['machine']}, {report['cpus']} CPUs, Python {report['python']}, numpy "
             f"{report['numpy']}, one BLAS thread; load average {load_before:.2f} before and {load_after:.2f} after. "
             f"Command: `python benchmarks/bench_flexible_solve.py`; fastest of {args.repeat} alternated rounds; "
             f"blocks of {FlexibleSystem.FREQUENCY_BLOCK} frequencies.", "",
             "| model | flexible DOF | 400-point solve, whole grid (s) | block (s) | speed-up | `evaluate`, whole grid (s) "
             "| block (s) | speed-up | response bit for bit | requirement values identical |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['flexible_dof']} | {r['solve_whole_s']:.3f} | {r['solve_block_s']:.3f} | "
                     f"{r['solve_speedup']:.2f}x | {r['evaluate_whole_s']:.2f} | {r['evaluate_block_s']:.2f} | "
                     f"{r['evaluate_speedup']:.2f}x | {r['bit_identical_response']} | "
                     f"{r['identical_requirement_values']} |")
    lines.append("")
    (out / "bench_flexible_solve.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
