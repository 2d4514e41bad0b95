"""Options of a study kind: their specs and their validation (one line per bad option)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

from ..errors import DesignError

__all__ = ["OptionSpec", "read_options", "require_increasing"]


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
    # defaults are copied: a list default must not be shared between studies
    return {s.name: (_read_option(s, data[s.name], source, section) if s.name in data else copy.deepcopy(s.default))
            for s in specs}


def require_increasing(options, lo_key, hi_key, source, section):
    """Refuse reversed or equal bounds."""
    if not options[lo_key] < options[hi_key]:
        raise DesignError(
            f"expected {lo_key} < {hi_key}, found {options[lo_key]!r} >= {options[hi_key]!r}",
            source, f"[{section}] {hi_key}")
