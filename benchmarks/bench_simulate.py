"""Wall time of a 100 s time-domain simulation, and an adaptive ODE solver for comparison.

Run:  python benchmarks/bench_simulate.py [--duration 100] [--repeat 3] [--out results/benchmarks]

One BLAS thread (set before numpy is imported), one process. For each mounting, the study's
default settings (output step 0.5 ms, 20 samples per 100 Hz period; control step 5 ms) are
timed ``--repeat`` times. For comparison, the linear structure alone (no controller, gimbals
frozen, the same imbalance wrench) is integrated over ``--ode-duration`` seconds with
``scipy.integrate.solve_ivp`` (LSODA and DOP853 at rtol 1e-8), and both its time and its
deviation from the exact discretisation are recorded.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _exact_open_loop(plant, D, w, t_eval):
    """Exact response of the linear structure to Re(D e^{i w t}) from rest, sampled at t_eval."""
    import scipy.linalg

    from vipopt.structure import first_order

    A, B = first_order(plant.M, plant.C, plant.K, plant.U)
    n = A.shape[0]
    out = np.zeros((len(t_eval), n))
    for k, tk in enumerate(t_eval):
        blk = np.block([[A.astype(complex), B.astype(complex)], [np.zeros((6, n)), 1j * w * np.eye(6)]])
        out[k] = (scipy.linalg.expm(blk * tk)[:n, n:] @ D).real
    return out


def ode_comparison(design, duration_s):
    from scipy.integrate import solve_ivp

    from vipopt.cmg import imbalance_phasors
    from vipopt.simulation import linear_plant
    from vipopt.structure import first_order

    plant = linear_plant(design, "vip")
    A, B = first_order(plant.M, plant.C, plant.K, plant.U)
    D = imbalance_phasors(design.cmg, np.zeros(4))[0]
    w = design.cmg.rotor_speed_rad_s
    BD = B @ D

    def f(t, x):
        return A @ x + (BD * np.exp(1j * w * t)).real

    t_eval = np.linspace(0.0, duration_s, 5)
    ref = _exact_open_loop(plant, D, w, t_eval)
    n = plant.M.shape[0]
    rows = plant.bus_rotation + n
    scale = np.abs(ref[:, rows]).max()
    out = []
    for method in ("LSODA", "DOP853"):
        start = time.perf_counter()
        sol = solve_ivp(f, (0.0, duration_s), np.zeros(A.shape[0]), method=method, rtol=1e-8, atol=1e-14,
                        t_eval=t_eval)
        wall = time.perf_counter() - start
        err = float(np.abs(sol.y.T[:, rows] - ref[:, rows]).max() / scale)
        out.append({"method": method, "simulated_s": duration_s, "wall_time_s": wall, "nfev": int(sol.nfev),
                    "rel_error_bus_rate": err, "wall_time_per_100_s": wall * 100.0 / duration_s, "restarts": 0})
    # a sampled controller changes the input every control step: the solver restarts there
    T = 5e-3
    steps = int(round(duration_s / T))
    x = np.zeros(A.shape[0])
    nfev = 0
    start = time.perf_counter()
    for k in range(steps):
        sol = solve_ivp(f, (k * T, (k + 1) * T), x, method="LSODA", rtol=1e-8, atol=1e-14)
        x = sol.y[:, -1]
        nfev += sol.nfev
    wall = time.perf_counter() - start
    err = float(np.abs(x[rows] - ref[-1, rows]).max() / scale)
    out.append({"method": "LSODA, restarted every 5 ms", "simulated_s": duration_s, "wall_time_s": wall,
                "nfev": int(nfev), "rel_error_bus_rate": err, "wall_time_per_100_s": wall * 100.0 / duration_s,
                "restarts": steps})
    return out


def main(argv=None):
    from vipopt.design_io import load_design
    from vipopt.simulation import simulate

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=100.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--ode-duration", type=float, default=1.0)
    p.add_argument("--out", default="results/benchmarks")
    args = p.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    design = load_design(root / "studies" / "paper_design.toml")
    simulate(design, 1.0)  # warm-up (imports, BLAS)
    runs = []
    for mounting in ("vip", "rigid"):
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            res = simulate(design, args.duration, mounting=mounting)
            times.append(time.perf_counter() - start)
        K = len(res.control_time_s) - 1
        runs.append({"mounting": mounting, "duration_s": args.duration, "control_steps": K,
                     "output_samples": len(res.time_s), "states": int(res.state.shape[1]),
                     "wall_time_min_s": min(times), "wall_time_median_s": float(np.median(times)),
                     "us_per_control_step": 1e6 * min(times) / K})
    ode = ode_comparison(design, args.ode_duration)
    info = {"machine": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "runs": runs, "ode_comparison": ode}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_simulate.json").write_text(json.dumps(info, indent=2) + "\n")
    lines = ["# Benchmark: 100 s time-domain simulation", "",
             f"Machine: {info['machine']} ({info['processor']}, {info['cpu_count']} cores, one used), Python "
             f"{info['python']}, numpy {info['numpy']}, one BLAS thread. Command: `python benchmarks/bench_simulate.py`.",
             "", "Study defaults: output step 0.5 ms (20 samples per 100 Hz period), control step 5 ms; "
             f"best of {args.repeat}.", "",
             "| mounting | simulated (s) | control steps | output samples | states | wall time, best (s) | "
             "median (s) | per control step (us) |", "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['mounting']} | {r['duration_s']:g} | {r['control_steps']} | {r['output_samples']} | "
                     f"{r['states']} | {r['wall_time_min_s']:.2f} | {r['wall_time_median_s']:.2f} | "
                     f"{r['us_per_control_step']:.0f} |")
    lines += ["", "Goal: under 60 s for 100 s on one core.", "",
              f"## An adaptive solver on the same structure ({args.ode_duration:g} s, no controller)", "",
              "`scipy.integrate.solve_ivp` on x' = A x + B Re(D e^{i Omega t}) (VIP, gimbals at 0), rtol 1e-8, "
              "against the exact solution:", "",
              "| method | wall time (s) | function evaluations | max error in bus rate (rel.) | extrapolated to 100 s (s) |",
              "|---|---|---|---|---|"]
    for r in ode:
        lines.append(f"| {r['method']} | {r['wall_time_s']:.2f} | {r['nfev']} | {r['rel_error_bus_rate']:.1e} | "
                     f"{r['wall_time_per_100_s']:.0f} |")
    lines += ["", "An adaptive solver is workable here too: the structure alone takes seconds per 100 s at "
              "rtol 1e-8, also when it restarts at every 5 ms control step as a sampled controller requires "
              "(last row; the controller and steering would add the same loop cost as in vipopt). The exact "
              "discretisation is chosen because it has no step error at all (so the frequency-domain "
              "cross-check measures the model, not a tolerance), its cost does not grow with the strut "
              "stiffness or the disturbance frequency, and it runs the whole closed loop faster than the "
              "restarted solver runs the open structure."]
    (out / "bench_simulate.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
