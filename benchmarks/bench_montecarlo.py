"""Monte Carlo at scale: 1e5 samples of the full requirement set on this machine's cores.

Run:  python benchmarks/bench_montecarlo.py [--samples N] [--workers W] [--out results/benchmarks]

Samples the scatter of studies/montecarlo.toml around the paper design, evaluates every sample
with the batched evaluator on local processes, and records the wall time and the probability of
meeting each requirement in ``bench_montecarlo.md`` and ``.json`` (the 1e5-row sample table is
not kept; the committed study writes its samples). Not a timed test.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    from vipopt.studies.montecarlo import run_montecarlo, sample_inputs
    from vipopt.studies.spec import load_study

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=100_000)
    p.add_argument("--workers", type=int, default=0, help="local processes (0: all cores)")
    p.add_argument("--out", default=str(ROOT / "results" / "benchmarks"))
    a = p.parse_args()
    study = load_study(ROOT / "studies" / "montecarlo.toml")
    o = study.options
    inputs = sample_inputs(study.design, a.samples, o["seed"], o["array_frequency_rel_sigma"],
                           o["array_damping_rel_sigma"], o["bus_inertia_rel_sigma"], o["strut_stiffness_rel_tol"],
                           o["strut_damping_rel_tol"])
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    table = run_montecarlo(study.design, inputs, "processes", o["chunk"], a.workers, quiet=False)
    wall = time.perf_counter() - t0
    passes = {c[5:]: float(table[c].mean()) for c in table.columns if c.startswith("pass_")}
    info = {"samples": a.samples, "workers": a.workers or os.cpu_count(), "wall_time_s": wall,
            "samples_per_s": a.samples / wall, "probability_all_met": float(table["feasible"].mean()),
            "probability_met": passes, "machine": platform.platform(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "load_average_1min_before": load0,
            "load_average_1min_after": os.getloadavg()[0]}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_montecarlo.json").write_text(json.dumps(info, indent=2) + "\n")
    lines = ["# Benchmark: Monte Carlo at scale", "",
             f"Machine: {info['machine']}, {info['cpus']} CPUs, Python {info['python']}; load average "
             f"{load0:.2f} before and {info['load_average_1min_after']:.2f} after. Command: "
             "`python benchmarks/bench_montecarlo.py`.", "",
             f"{a.samples} samples of the scatter in `studies/montecarlo.toml` around the paper design, full "
             f"requirement set (batched, exact), {info['workers']} local processes: **{wall:.1f} s**, "
             f"{info['samples_per_s']:.0f} samples/s.", "",
             "| requirement | probability met |", "|---|---|"]
    lines += [f"| {k} | {100 * v:.2f} % |" for k, v in passes.items()]
    lines += ["", f"All requirements together: {100 * info['probability_all_met']:.2f} %."]
    (out / "bench_montecarlo.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
