"""Inputs that used to crash, hang or exhaust the machine (issue 12, "Inputs that crash, hang or
exhaust the machine"): each is one line on stderr, exit 2, and nothing is written."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import vipopt
from vipopt.errors import DesignError

ROOT = Path(__file__).resolve().parents[1]


def _vipopt(*args):
    r = subprocess.run([sys.executable, "-m", "vipopt", *map(str, args)], capture_output=True, text=True, timeout=60)
    return r.returncode, r.stderr


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text())
    return tmp_path


def _one_line_exit_2(code, err, fragment):
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("vipopt: error: ") and fragment in err, err


def test_devices_fifos_and_oversized_files_are_refused_before_reading(folder):
    os.symlink("/dev/zero", folder / "zero.toml")
    _one_line_exit_2(*_vipopt("check", folder / "zero.toml"), "expected a regular design file")
    os.mkfifo(folder / "fifo.toml")  # opening it would block forever
    _one_line_exit_2(*_vipopt("check", folder / "fifo.toml"), "expected a regular design file")
    (folder / "big.toml").write_bytes(b"# " + b"x" * (5 * 1024 * 1024) + b"\n")
    _one_line_exit_2(*_vipopt("check", folder / "big.toml"), "at most 4096 KiB")
    (folder / "s.toml").write_text('[study]\nkind = "evaluate"\ndesign = "zero.toml"\n')
    _one_line_exit_2(*_vipopt("run", folder / "s.toml", "--results-dir", folder / "r"), "expected a regular")
    (folder / "res").mkdir()
    os.symlink("/dev/zero", folder / "res" / "run.json")
    _one_line_exit_2(*_vipopt("plot", folder / "res"), "expected a regular run.json")
    assert not (folder / "r").exists()


def test_encodings_and_deep_nesting_are_one_line(folder):
    text = (ROOT / "studies" / "paper_design.toml").read_text()
    (folder / "u16.toml").write_text(text, encoding="utf-16")
    _one_line_exit_2(*_vipopt("check", folder / "u16.toml"), "expected UTF-8 text")
    (folder / "latin.toml").write_bytes(text.encode() + "# caf\xe9\n".encode("latin-1"))
    _one_line_exit_2(*_vipopt("check", folder / "latin.toml"), "expected UTF-8 text")
    (folder / "deep.toml").write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    _one_line_exit_2(*_vipopt("check", folder / "deep.toml"), "nested too deeply")
    (folder / "res").mkdir()
    (folder / "res" / "run.json").write_text("[" * 5000 + "]" * 5000)
    _one_line_exit_2(*_vipopt("plot", folder / "res"), "nested too deeply")


@pytest.mark.parametrize("name", ["a\nb", "   ", "-rf", "*", "~x", "a" * 300, ".hidden", "a b"])
def test_study_names_that_are_no_plain_folder_name_are_refused(folder, name):
    import json

    (folder / "s.toml").write_text(f'[study]\nkind = "evaluate"\ndesign = "design.toml"\nname = {json.dumps(name)}\n')
    _one_line_exit_2(*_vipopt("run", folder / "s.toml", "--results-dir", folder / "r"), "[study] name")
    assert not (folder / "r").exists()


def test_repeated_isolation_directions_are_refused():
    with pytest.raises(DesignError, match=r"\[requirements\] isolation_directions: expected each direction once"):
        vipopt.Requirements(isolation_directions=("x", "x"))
