"""Writing results: one directory per study, replaced atomically.

A run writes into a temporary sibling directory; only when every file is written is the old
``results/<study>/`` swapped out, so a failed run leaves the previous results intact.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..design import Requirements
from ..errors import DesignError
from ..schema import read_text_file

__all__ = ["results_directory", "write_csv", "write_json", "jsonable", "progress", "git_commit", "package_version", "requirements_from_json", "read_run_info",
           "nonfinite_cells"]


@contextmanager
def results_directory(root, name):
    """Yield a fresh temporary directory that replaces ``root/name`` on success."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=root))
    tmp.chmod(0o755)  # mkdtemp makes it private; results are for everyone to read
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    final = root / name
    old = None
    if final.exists():
        old = root / f".{name}-old-{os.getpid()}"
        final.rename(old)
    tmp.rename(final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def progress(iterable, quiet, desc, total=None):
    """A progress bar over ``iterable`` (none when quiet)."""
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, total=total, disable=quiet, leave=False)


def write_csv(frame, path):
    """Write a pandas DataFrame with full float precision; NaN is written as 'nan'."""
    frame.to_csv(path, index=False, float_format="%.10g", na_rep="nan")


def jsonable(value):
    """A copy of nested data with numpy scalars and arrays as Python values, non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(data, path):
    """Write JSON; infinities and NaN become null."""
    Path(path).write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")


def git_commit():
    """The current git commit of the working directory, or None."""
    try:
        # the commit of the vipopt source tree, wherever the command runs from
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def package_version():
    """The installed vipopt version (``"unknown"`` when run from an uninstalled tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vipopt")
    except PackageNotFoundError:
        return "unknown"


def requirements_from_json(data):
    """The :class:`~vipopt.design.Requirements` recorded in run.json (``dataclasses.asdict``);
    fields left out take their defaults."""
    fields = {f.name for f in dataclasses.fields(Requirements)}
    return Requirements(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items() if k in fields})


def read_run_info(folder):
    """run.json of a results folder, as a dict.

    Raises
    ------
    DesignError
        When the folder has no readable run.json.
    """
    path = Path(folder) / "run.json"
    if not path.exists():
        raise DesignError("expected a results folder written by 'vipopt run', found no run.json", folder)
    text = read_text_file(path, "run.json")
    try:
        data = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer of more than 4300 digits
        raise DesignError(f"not valid JSON ({str(exc).splitlines()[0][:120]})", path) from None
    except RecursionError:
        raise DesignError("not valid JSON (nested too deeply)", path) from None
    if not isinstance(data, dict):
        raise DesignError("expected a JSON object", path)
    return data


def nonfinite_cells(folder):
    """Number of NaN and infinite numeric cells of each CSV file of a results folder.

    A run records these counts in run.json (``nonfinite_cells``); ``vipopt plot`` compares them
    with the files it redraws, to warn about cells edited by hand.

    Returns
    -------
    dict
        File name to count.
    """
    import pandas as pd

    out = {}
    for path in sorted(Path(folder).glob("*.csv")):
        try:
            values = pd.read_csv(path).select_dtypes("number").to_numpy(float)
        except (ValueError, OSError, pd.errors.ParserError):
            continue  # an unreadable file is reported by the redraw itself
        out[path.name] = int((~np.isfinite(values)).sum())
    return out

