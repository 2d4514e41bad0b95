"""Ctrl-C (issue 12).

The Ctrl-C tests send SIGINT to the process group of a ``vipopt run`` subprocess, as a terminal
does, so the workers of a process pool get it too.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]


def _start(study, results):
    return subprocess.Popen([sys.executable, "-m", "vipopt", "run", str(study), "--results-dir", str(results),
                             "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for_temp(results, name, proc, timeout=60.0):
    """Wait until the run has made its temporary folder (it is then past loading its files)."""
    t0 = time.monotonic()
    while not list(results.glob(f".{name}[-~]*")):  # [-~]: also the names before issue 12
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def _wait_for_ipopt(proc, timeout=60.0):
    """Wait until CasADi has loaded its IPOPT plugin (``nlpsol`` is being built)."""
    t0 = time.monotonic()
    while "libcasadi_nlpsol_ipopt" not in Path(f"/proc/{proc.pid}/maps").read_text():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _previous_results(results, name):
    """A results folder as a previous run left it."""
    (results / name).mkdir(parents=True)
    (results / name / "run.json").write_text('{"study": "previous"}\n')
    (results / name / "table.csv").write_bytes(os.urandom(1000))
    return _snapshot(results / name)


def _interrupt(proc):
    os.killpg(proc.pid, signal.SIGINT)
    t0 = time.monotonic()
    out, err = proc.communicate(timeout=30)
    return proc.returncode, out, err, time.monotonic() - t0


def _codesign(tmp_path):
    study = tmp_path / "codesign.toml"
    study.write_text((ROOT / "studies" / "codesign.toml").read_text()
                     .replace('"paper_design.toml"', f'"{ROOT / "studies" / "paper_design.toml"}"')
                     .replace("starts = 3", "starts = 1"))
    return study


def test_ctrl_c_during_ipopt_stops_the_run_and_keeps_the_previous_results(tmp_path):
    results = tmp_path / "results"
    before = _previous_results(results, "codesign")
    proc = _start(_codesign(tmp_path), results)
    _wait_for_ipopt(proc)
    time.sleep(2.5)  # nlpsol takes about 1 s, the first start's IPOPT solve about 5 s
    code, out, err, after = _interrupt(proc)
    assert (code, out, err) == (130, "", "vipopt: interrupted\n")  # not the CasADi warning, not a traceback
    assert after < 3.0
    assert _snapshot(results / "codesign") == before
    assert [p.name for p in results.iterdir()] == ["codesign"]


def test_an_interrupted_solve_raises_and_is_never_reported():
    """In-process: SIGINT from a thread while IPOPT runs ends ``solve`` with KeyboardInterrupt."""
    script = """
import os, signal, threading, time
from vipopt.design import paper_design
from vipopt.optimize import CoDesignProblem, DesignVariable
problem = CoDesignProblem(paper_design(), [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6, scale="log"),
                                          DesignVariable("strut_damping_n_s_per_m", 50.0, 5e3, scale="log")])
threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
t0 = time.perf_counter()
try:
    r = problem.solve()
    print("returned", r.status, r.success, round(time.perf_counter() - t0, 1))
except KeyboardInterrupt:
    print("KeyboardInterrupt", round(time.perf_counter() - t0, 1))
print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = out.stdout.split()
    assert lines[0] == "KeyboardInterrupt" and float(lines[1]) < 2.0 and lines[2] == "True", out.stdout + out.stderr
    assert "KeyboardInterruptException" not in out.stderr


def test_ctrl_c_during_a_sweep_on_processes_is_one_line(tmp_path):
    study = tmp_path / "big.toml"
    study.write_text(f'[study]\nkind = "sweep"\ndesign = "{ROOT / "studies" / "paper_design.toml"}"\n[sweep]\n'
                     'x = { parameter = "strut_stiffness_n_per_m", min = 2.0e4, max = 2.0e6, points = 400 }\n'
                     'y = { parameter = "strut_damping_n_s_per_m", min = 50, max = 5000, points = 40 }\n'
                     'backend = "processes"\nworkers = 2\n')
    results = tmp_path / "results"
    before = _previous_results(results, "big")
    proc = _start(study, results)
    _wait_for_temp(results, "big", proc)
    time.sleep(1.0)
    code, out, err, after = _interrupt(proc)
    assert (code, out, err) == (130, "", "vipopt: interrupted\n")
    assert after < 3.0
    assert _snapshot(results / "big") == before
    assert [p.name for p in results.iterdir()] == ["big"]
