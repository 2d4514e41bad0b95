"""The option reference of every study kind, built from the kinds' :class:`~vipopt.schema.Field`
specs, so that ``vipopt kinds KIND`` and README's tables (``vipopt kinds --markdown``) never drift
from what the reader accepts."""

from __future__ import annotations

import math

from . import KINDS
from ..schema import NO_DEFAULT, unit_of

__all__ = ["STUDY_KEYS", "option_rows", "kind_text", "kinds_text", "markdown_reference"]

#: The keys of a study file's [study] table: (key, type, default, sentence).
STUDY_KEYS = (
    ("kind", "string", "required", "The study kind: " + ", ".join(KINDS) + "."),
    ("design", "string", "required", "Path of the design file, relative to the study file."),
    ("name", "string", "file stem", "Name of the results folder, results/<name>/."),
)

_TYPES = {"number": "number", "int": "integer", "numbers": "list of numbers", "string": "string",
          "strings": "list of strings", "bool": "true or false", "table": "table", "list": "list of numbers"}


def _default_text(field):
    d = field.default
    if d is NO_DEFAULT or d is None:
        return "-"
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"' if d else '""'
    if isinstance(d, list):
        return "[" + ", ".join(_default_text_value(v) for v in d) + "]"
    return _default_text_value(d)


def _default_text_value(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:g}"
    return str(v)


def option_rows(kind):
    """(key, type, default, unit, sentence) of every option of a kind, in the reader's order."""
    rows = []
    for f in KINDS[kind].options:
        kind_text = _TYPES.get(f.kind, f.kind)
        if f.choices:
            kind_text += " (" + ", ".join(map(str, f.choices)) + ")"
        if f.maximum < math.inf:
            kind_text += f", at most {f.maximum:,.0f}" if f.maximum < 1e18 else ""
        rows.append((f.name, kind_text, _default_text(f), unit_of(f), f.doc))
    return rows


def kinds_text():
    """One line per kind: its name and what it does."""
    width = max(map(len, KINDS))
    return "\n".join(f"{name:<{width}}  {k.help}" for name, k in KINDS.items())


def kind_text(kind):
    """Every option of a kind, aligned, with the [study] keys first."""
    lines = [f"{kind}: {KINDS[kind].help}", "", "[study]"]
    rows = [(k, t, d, "", s) for k, t, d, s in STUDY_KEYS]
    lines += _aligned(rows)
    lines += ["", f"[{kind}]"]
    lines += _aligned(option_rows(kind)) or ["  (no options)"]
    return "\n".join(lines)


def _aligned(rows):
    if not rows:
        return []
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    return [f"  {k:<{w[0]}}  {t:<{w[1]}}  {d:<{w[2]}}  {u:<{w[3]}}  {s}".rstrip() for k, t, d, u, s in rows]


def markdown_reference():
    """The options of every kind as Markdown tables (README's "Study options")."""
    out = ["Every study file has a `[study]` table:", "", "| key | type | default | meaning |", "|---|---|---|---|"]
    out += [f"| `{k}` | {t} | {d} | {s} |" for k, t, d, s in STUDY_KEYS]
    for name, k in KINDS.items():
        out += ["", f"#### `[{name}]`: {k.help}", ""]
        rows = option_rows(name)
        if not rows:
            out.append("No options.")
            continue
        out += ["| key | type | default | unit | meaning |", "|---|---|---|---|---|"]
        out += [f"| `{key}` | {t} | `{d}` | {u} | {s} |" for key, t, d, u, s in rows]
    return "\n".join(out) + "\n"
