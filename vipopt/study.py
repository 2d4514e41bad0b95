"""Study files: what to compute for a design, and where the results go.

A study file names its kind and its design::

    [study]
    kind = "paper_reproduction"      # one of vipopt.study.KINDS
    design = "paper_design.toml"     # relative to the study file
    name = "paper_reproduction"      # results/<name>/; defaults to the file's stem

    [paper_reproduction]             # options of the kind; omitted keys take defaults
    freq_min_hz = 0.001

Every run writes results/<name>/ atomically: the tables (CSV, unit suffixes in the column
names), the plots (PNG), a copy of the study and design files, run.json (version, git commit,
wall time) and summary.md.
"""

from __future__ import annotations

import math
import platform
import shutil
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .design_io import load_design
from .errors import DesignError
from .report import git_commit, results_directory, write_json

__all__ = ["Study", "load_study", "run_study", "OptionSpec", "read_options", "require_increasing"]


@dataclass(frozen=True)
class OptionSpec:
    """One option of a study kind.

    Attributes
    ----------
    name : str
    kind : str
        ``"number"``, ``"int"``, ``"numbers"``, ``"string"``, ``"strings"``, ``"bool"`` or
        ``"table"`` (checked by the kind's own validator).
    default : object
    check : str
        ``"positive"``, ``"nonnegative"``, ``"unit_interval"`` or ``""``.
    choices : tuple, optional
    """

    name: str
    kind: str
    default: object
    check: str = ""
    choices: tuple = ()


@dataclass(frozen=True)
class Study:
    """A parsed study file."""

    path: Path
    name: str
    kind: str
    design_path: Path
    design: object
    options: dict


def _fmt(v):
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_option(spec, value, source, section):
    key = f"[{section}] {spec.name}"

    def fail(expected, found):
        raise DesignError(f"expected {expected}, found {_fmt(found)}", source, key)

    if spec.kind in ("number", "int"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail("a number", value)
        if spec.kind == "int" and not float(value).is_integer():
            fail("an integer", value)
        if not math.isfinite(float(value)):
            fail("a finite number", value)
        out = int(value) if spec.kind == "int" else float(value)
        vals = [out]
    elif spec.kind == "numbers":
        if not isinstance(value, list) or not value or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            fail("a non-empty list of numbers", value)
        if not all(math.isfinite(float(v)) for v in value):
            fail("finite numbers", value)
        out = [float(v) for v in value]
        vals = out
    elif spec.kind == "string":
        if not isinstance(value, str):
            fail("a string", value)
        out = value
        vals = []
    elif spec.kind == "table":
        if not isinstance(value, dict):
            fail("a table", value)
        out = value
        vals = []
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            fail("true or false", value)
        out = value
        vals = []
    elif spec.kind == "strings":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            fail("a non-empty list of strings", value)
        out = list(value)
        vals = []
    else:  # pragma: no cover
        raise AssertionError(spec.kind)
    if spec.choices:
        for v in ([out] if isinstance(out, str) else out if isinstance(out, list) else []):
            if v not in spec.choices:
                fail(f"one of {', '.join(map(str, spec.choices))}", v)
    if spec.check == "positive" and any(v <= 0 for v in vals):
        fail("positive values", value)
    if spec.check == "nonnegative" and any(v < 0 for v in vals):
        fail("non-negative values", value)
    if spec.check == "unit_interval" and any(not 0 <= v <= 1 for v in vals):
        fail("values between 0 and 1", value)
    return out


def read_options(specs, data, source, section):
    """Validate one option table against its specs; unknown keys are refused."""
    allowed = [s.name for s in specs]
    if not isinstance(data, dict):
        raise DesignError(f"expected a table, found {_fmt(data)}", source, f"[{section}]")
    for key in data:
        if key not in allowed:
            raise DesignError(f"unknown key; allowed keys are {', '.join(allowed) or '(none)'}",
                              source, f"[{section}] {key}")
    return {s.name: (_read_option(s, data[s.name], source, section) if s.name in data else s.default)
            for s in specs}


def require_increasing(options, lo_key, hi_key, source, section):
    """Refuse reversed or equal bounds."""
    if not options[lo_key] < options[hi_key]:
        raise DesignError(
            f"expected {lo_key} < {hi_key}, found {options[lo_key]!r} >= {options[hi_key]!r}",
            source, f"[{section}] {hi_key}")


_STUDY_KEYS = ("kind", "design", "name")


def load_study(path):
    """Read and validate a study file and its design.

    Raises
    ------
    DesignError
        With one line naming the file and the key.
    """
    from . import studies  # registers the kinds

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise DesignError(f"cannot read the file ({exc.strerror})", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"not valid TOML ({exc})", path) from None
    src = str(path)
    if "study" not in data:
        raise DesignError("missing section; expected [study] with kind and design", src, "[study]")
    head = data["study"]
    if not isinstance(head, dict):
        raise DesignError(f"expected a table, found {_fmt(head)}", src, "[study]")
    for key in head:
        if key not in _STUDY_KEYS:
            raise DesignError(f"unknown key; allowed keys are {', '.join(_STUDY_KEYS)}", src, f"[study] {key}")
    kind = head.get("kind")
    if not isinstance(kind, str) or kind not in studies.KINDS:
        raise DesignError(f"expected a study kind from {', '.join(sorted(studies.KINDS))}, found {_fmt(kind)}",
                          src, "[study] kind")
    if not isinstance(head.get("design"), str):
        raise DesignError(f"expected the path of a design file, found {_fmt(head.get('design'))}",
                          src, "[study] design")
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not name or any(c in name for c in "/\\") or name.startswith("."):
        raise DesignError(f"expected a plain folder name, found {_fmt(name)}", src, "[study] name")
    for key in data:
        if key not in ("study", kind):
            raise DesignError(f"unknown section; a '{kind}' study allows [study] and [{kind}]", src, f"[{key}]")
    design_path = (path.parent / head["design"]).resolve()
    design = load_design(design_path)
    spec = studies.KINDS[kind]
    options = read_options(spec.options, data.get(kind, {}), src, kind)
    if spec.validate is not None:
        options["_design"] = design  # for checks that need it; removed below
        spec.validate(options, src, kind)
        options.pop("_design")
    return Study(path, name, kind, design_path, design, options)


def _close_figures():
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")


def run_study(study, results_root="results", quiet=False):
    """Run a study and write ``results_root/<name>/``.

    Returns
    -------
    Path
        The results directory.
    """
    from . import __version__, studies

    spec = studies.KINDS[study.kind]
    start = time.perf_counter()
    with results_directory(results_root, study.name) as out:
        info = spec.run(study, out, quiet) or {}
        shutil.copyfile(study.path, out / study.path.name)
        shutil.copyfile(study.design_path, out / ("design_" + study.design_path.name))
        run = {
            "study": study.name,
            "kind": study.kind,
            "vipopt_version": __version__,
            "git_commit": git_commit(),
            "python": platform.python_version(),
            "machine": platform.machine(),
            "wall_time_s": time.perf_counter() - start,
            "numpy": np.__version__,
        }
        run.update(info)
        write_json(run, out / "run.json")
    _close_figures()
    return Path(results_root) / study.name
