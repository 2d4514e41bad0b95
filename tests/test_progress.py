"""Progress (issue 13): tqdm bars on a terminal, plain lines elsewhere, nothing when quiet."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vipopt import progress as report
from vipopt.progress import progress

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr(report._PlainProgress, "clock", staticmethod(c))
    monkeypatch.delenv("VIPOPT_PROGRESS_SECONDS", raising=False)
    monkeypatch.setattr(report, "_stderr_is_terminal", lambda: False)
    return c


def test_plain_lines_every_tenth_at_most_once_a_second(clock, capsys):
    for _ in progress(range(750), False, "sweep", unit="points"):
        clock.t += 0.01  # 7.5 s in all: a tenth (75 points) takes 0.75 s
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert "\x1b[" not in err and "\r" not in err
    assert all(re.fullmatch(r"sweep: \d+/750 points \(\d+ %\), \d+ s", line) for line in lines[:-1]), lines
    assert lines[-1] == "sweep: 750/750 points (100 %), done in 7.5 s"
    counts = [int(re.match(r"sweep: (\d+)/", line).group(1)) for line in lines]
    assert counts == sorted(counts) and 5 <= len(lines) <= 11
    progress_counts = counts[:-1]  # the last line is the 'done' one
    assert all(b - a >= 99 for a, b in zip(progress_counts, progress_counts[1:]))  # at most one a second


def test_plain_lines_for_a_slow_loop_come_at_every_tenth_and_every_five_seconds(clock, capsys):
    with progress(None, False, "Monte Carlo", total=4, unit="samples") as bar:
        for _ in range(4):
            clock.t += 12.0
            bar.update()
    assert capsys.readouterr().err.splitlines() == [
        "Monte Carlo: 1/4 samples (25 %), 12 s", "Monte Carlo: 2/4 samples (50 %), 24 s",
        "Monte Carlo: 3/4 samples (75 %), 36 s", "Monte Carlo: 4/4 samples (100 %), done in 48.0 s"]
    with progress(None, False, "IPOPT", unit="iterations") as bar:  # no total: every 5 s
        for _ in range(30):
            clock.t += 0.5
            bar.update()
    assert capsys.readouterr().err.splitlines() == [
        "IPOPT: 10 iterations, 5 s", "IPOPT: 20 iterations, 10 s", "IPOPT: 30 iterations, 15 s",
        "IPOPT: 30 iterations, done in 15.0 s"]


def test_a_fast_loop_writes_nothing(clock, capsys):
    for _ in progress(range(100), False, "quick"):
        clock.t += 0.001
    assert capsys.readouterr().err == ""


def test_nested_plain_lines_name_the_outer_step_and_have_no_escape_codes(clock, capsys):
    steps = progress(None, False, "attitude study", total=7, unit="steps")
    steps.update(4)
    for _ in progress(range(10), False, "feasibility map", unit="points"):
        clock.t += 2.0
    steps.update(3)
    steps.close()
    err = capsys.readouterr().err
    assert "\x1b[" not in err
    lines = err.splitlines()
    assert lines[0] == "attitude study 5/7 > feasibility map: 1/10 points (10 %), 2 s"
    assert lines[9] == "attitude study 5/7 > feasibility map: 10/10 points (100 %), done in 20.0 s"
    assert lines[-1] == "attitude study: 7/7 steps (100 %), done in 20.0 s"


def test_an_error_leaves_no_done_line_and_no_stale_outer_bar(clock, capsys):
    with pytest.raises(ValueError):
        with progress(None, False, "outer", total=3) as bar:
            clock.t += 3
            bar.update()
            raise ValueError
    for _ in progress(range(2), False, "after"):
        clock.t += 3
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["outer: 1/3 it (33 %), 3 s", "after: 1/2 it (50 %), 3 s", "after: 2/2 it (100 %), done in 6.0 s"]


def test_quiet_writes_nothing_and_a_terminal_gets_a_tqdm_bar(clock, capsys, monkeypatch):
    bar = progress(range(5), True, "quiet")
    assert list(bar) == list(range(5))
    bar.update(3)
    bar.close()
    assert capsys.readouterr().err == ""
    from tqdm import tqdm

    monkeypatch.setattr(report, "_stderr_is_terminal", lambda: True)
    bar = progress(range(3), False, "terminal")
    assert isinstance(bar, tqdm) and list(bar) == [0, 1, 2]


def _run(tmp_path, *extra, env=None):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text())
    study = tmp_path / "small.toml"
    study.write_text('[study]\nkind = "sweep"\ndesign = "design.toml"\n\n[sweep]\n'
                     'x = { parameter = "strut_stiffness_n_per_m", min = 2e4, max = 2e6, points = 20 }\n'
                     'y = { parameter = "strut_damping_n_s_per_m", min = 50, max = 5000, points = 6 }\n'
                     'backend = "serial"\nchunk = 12\n')
    with open(tmp_path / "stderr.txt", "w") as err:  # a file: not a terminal
        proc = subprocess.run([sys.executable, "-m", "vipopt", "run", str(study), "--results-dir",
                               str(tmp_path / "r"), *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=err,
                              text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
    return proc, (tmp_path / "stderr.txt").read_text()


def test_a_run_logged_to_a_file_writes_plain_lines(tmp_path):
    proc, err = _run(tmp_path, env={"VIPOPT_PROGRESS_SECONDS": "0"})
    assert proc.returncode == 0, err
    assert "\x1b[" not in err and "\r" not in err
    lines = err.splitlines()
    assert lines, "no progress lines"
    assert all(re.fullmatch(r"sweep: \d+/120 points \(\d+ %\)(, \d+ s|, done in \d+\.\d s)", x) for x in lines), lines
    assert lines[-1].startswith("sweep: 120/120 points (100 %), done in ")
    assert len(lines) == 10  # 12 points a chunk: every chunk is another tenth (9 lines), then the last line


def test_quiet_run_logged_to_a_file_writes_nothing(tmp_path):
    proc, err = _run(tmp_path, "--quiet", env={"VIPOPT_PROGRESS_SECONDS": "0"})
    assert proc.returncode == 0 and err == ""
