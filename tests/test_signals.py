"""Ctrl-C, runs finishing together and leftovers of killed runs (issue 12).

The Ctrl-C tests send SIGINT to the process group of a ``vipopt run`` subprocess, as a terminal
does, so the workers of a process pool get it too.
"""

import dataclasses
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vipopt.cli import main
from vipopt.studies.report import results_directory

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


# -- runs finishing together ---------------------------------------------------------------------

FILES = 20


def _writer(root, rounds, barrier, errors):
    for r in range(rounds):
        try:
            with results_directory(root, "s") as out:
                token = f"{os.getpid()} {r}\n"
                for i in range(FILES):
                    (out / f"f{i}.txt").write_text(token)
                barrier.wait(timeout=60)  # every writer is done writing: all swap at once
        except Exception as exc:  # noqa: BLE001 - counted by the test
            errors.put(f"{type(exc).__name__}: {exc}")
        barrier.wait(timeout=60)  # all are done: the test checks the folder
        barrier.wait(timeout=60)  # before the next round starts


def test_runs_finishing_together_replace_the_folder_one_after_the_other(tmp_path):
    ctx = multiprocessing.get_context("fork")
    writers, rounds = 4, 30
    barrier, errors = ctx.Barrier(writers + 1), ctx.Queue()
    procs = [ctx.Process(target=_writer, args=(tmp_path, rounds, barrier, errors), daemon=True)
             for _ in range(writers)]
    for p in procs:
        p.start()
    pids = {str(p.pid) for p in procs}
    seen = set()
    try:
        for r in range(rounds):
            barrier.wait(timeout=60)  # released together
            barrier.wait(timeout=60)  # all have left results_directory
            tokens = {(tmp_path / "s" / f"f{i}.txt").read_text() for i in range(FILES)}
            assert len(tokens) == 1, tokens  # one complete run
            pid, rnd = tokens.pop().split()
            assert pid in pids and rnd == str(r)
            seen.add(pid)
            assert sorted(p.name for p in tmp_path.iterdir()) == ["s"], r
            assert len(list((tmp_path / "s").iterdir())) == FILES
            barrier.wait(timeout=60)
    finally:
        for p in procs:
            p.join(timeout=60)
            p.kill()
    found = []
    while not errors.empty():
        found.append(errors.get())
    assert not found, f"{len(found)} of {writers * rounds} finishes failed: {found[:3]}"


# -- leftovers -----------------------------------------------------------------------------------

def _evaluate_study(tmp_path, name="s"):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text())
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[study]\nkind = "evaluate"\nname = "{name}"\ndesign = "design.toml"\n[evaluate]\npoints = 50\n')
    return path


def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_a_later_run_removes_the_temporary_folder_of_a_killed_run(tmp_path):
    results = tmp_path / "results"
    proc = _start(_codesign(tmp_path), results)
    _wait_for_temp(results, "codesign", proc)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert [p.name for p in results.iterdir()][0].startswith(".codesign")  # left behind
    assert main(["run", str(_evaluate_study(tmp_path, "codesign")), "--results-dir", str(results), "--quiet"]) == 0
    assert [p.name for p in results.iterdir()] == ["codesign"]


def test_temporary_folders_of_running_or_foreign_runs_are_kept(tmp_path):
    from vipopt.studies.report import _host

    host = _host()
    sleeper = subprocess.Popen(["sleep", "30"])
    try:
        # a running run's, another machine's, and another study's whose name starts with "s-"
        keep = [tmp_path / f".s~tmp.{host}.{sleeper.pid}.aaaa", tmp_path / f".s~tmp.otherhost.{_dead_pid()}.bbbb",
                tmp_path / f".s-2~tmp.{host}.{_dead_pid()}.ffff"]
        gone = [tmp_path / f".s~tmp.{host}.{_dead_pid()}.cccc", tmp_path / f".s~old.{host}.{_dead_pid()}.dddd"]
        for p in keep + gone:
            p.mkdir()
            (p / "x.csv").write_text("1\n")
        (tmp_path / "s").mkdir()
        with results_directory(tmp_path, "s") as out:
            (out / "run.json").write_text("{}\n")
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["s"] + [p.name for p in keep])
    finally:
        sleeper.kill()
        sleeper.wait()


def test_previous_results_moved_aside_by_a_killed_swap_come_back(tmp_path):
    from vipopt.studies.report import _host

    old = tmp_path / f".s~old.{_host()}.{_dead_pid()}.eeee"
    old.mkdir()
    (old / "run.json").write_text("previous\n")

    with pytest.raises(RuntimeError):
        with results_directory(tmp_path, "s"):
            raise RuntimeError("failed run")
    assert [p.name for p in tmp_path.iterdir()] == ["s"]
    assert (tmp_path / "s" / "run.json").read_text() == "previous\n"


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_a_failed_first_run_leaves_no_results_root(tmp_path, monkeypatch, error):
    import vipopt.studies as studies

    def boom(*args, **kwargs):
        raise error("stop")

    kind = studies.KINDS["evaluate"]
    monkeypatch.setitem(studies.KINDS, "evaluate", dataclasses.replace(kind, run=boom))
    results = tmp_path / "new" / "results"
    code = main(["run", str(_evaluate_study(tmp_path)), "--results-dir", str(results), "--quiet"])
    assert code == (3 if error is RuntimeError else 130)
    assert not (tmp_path / "new").exists()


def test_a_failed_run_keeps_a_results_root_it_did_not_make(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    with pytest.raises(RuntimeError):
        with results_directory(results, "s"):
            raise RuntimeError("failed run")
    assert results.is_dir() and not list(results.iterdir())


def test_ctrl_c_during_the_swap_lets_it_finish(tmp_path):
    """A SIGINT while the old folder is moved aside waits until the new one is in place."""
    script = f"""
import os, signal
from pathlib import Path
import vipopt.studies.report as report
root = Path({str(tmp_path)!r})
(root / "s").mkdir()
(root / "s" / "run.json").write_text("previous")
sibling = report._sibling

def interrupting(root, name, kind):
    if kind == "old":
        os.kill(os.getpid(), signal.SIGINT)
    return sibling(root, name, kind)

report._sibling = interrupting
try:
    with report.results_directory(root, "s") as out:
        (out / "run.json").write_text("new")
except KeyboardInterrupt:
    print("KeyboardInterrupt")
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.stdout == "KeyboardInterrupt\n", out.stdout + out.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["s"]
    assert (tmp_path / "s" / "run.json").read_text() == "new"


@pytest.mark.parametrize("delay_s", [0.15, 0.3, 0.6])
def test_ctrl_c_while_starting_is_one_line(tmp_path, delay_s):
    """vipopt/__init__ imported every module before main() ran (0.8 to 2.5 s), so an early Ctrl-C was a
    traceback; the package now imports on first use and the command line starts in tens of ms."""
    study = tmp_path / "s.toml"
    study.write_text(f'[study]\nkind = "evaluate"\ndesign = "{ROOT / "studies" / "paper_design.toml"}"\n')
    proc = _start(study, tmp_path / "r")
    time.sleep(delay_s)
    code, _out, err, _wait = _interrupt(proc)
    if code == 0:  # finished before the signal: nothing to check
        return
    assert code == 130 and err == "vipopt: interrupted\n", (code, err)
    assert not (tmp_path / "r").exists()


def test_importing_vipopt_loads_no_numerical_library():
    code = ("import sys, vipopt, vipopt.cli; bad = [m for m in ('numpy', 'scipy', 'casadi', 'cvxpy', 'pandas') "
            "if m in sys.modules]; print(bad); assert not bad; vipopt.simulate; vipopt.studies.simulate; "
            "assert callable(vipopt.simulate)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
