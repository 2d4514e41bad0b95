"""A seeded corpus of mutated design and study files, and a runner that puts each through the CLI.

Issue 12 ("Done when"): a corpus of at least 1000 mutated design and study files gives no
traceback, no exit 3, no hang and no partial results folder. :func:`make_case` builds case
``i`` of a corpus from ``random.Random(f"{seed}:{i}")``, so a case does not depend on how many
are generated and the default suite's sample is the start of the full corpus.

A case is a folder of files (``design.toml``, ``study.toml`` and whatever a mutation adds:
links to ``/dev/zero``, FIFOs, binary, UTF-16 and latin-1 files, 5000-deep nesting) and the
commands run on it:

- a *design* case mutates ``studies/paper_design.toml`` or ``studies/chosen_design.toml``
  and runs ``vipopt check design.toml``, then ``vipopt run study.toml`` of a cheap study of
  the mutated design;
- a *study* case mutates one of the base studies :data:`BASE_STUDIES` (one per kind, each a
  second or so when valid) and runs ``vipopt run study.toml``.

The optimize, pareto and attitude_loop studies take 10 to 30 s when valid (IPOPT starts,
root-findings), so a valid one runs with its kind's ``run`` replaced by a stub that writes one
file (:data:`STUBBED`): parsing, validation, the results folder and run.json are exercised, the
solver is not. Every invalid one runs for real.

:func:`run_case` runs the commands in-process (``vipopt.cli.main``) with stdout and stderr
captured at the file-descriptor level, every Python warning shown (``simplefilter("always")``,
so a warning is not hidden because an earlier case printed it) and a timer that ends a command
after ``timeout`` seconds (a hang). A command is a defect when

- an exception leaves ``main`` (a traceback), stderr holds "Traceback" or "internal error",
  or the exit code is 3 or not one of 0, 1, 2;
- it exits 2 and stderr is not exactly one line ``vipopt: error: ...``, or the results folder
  exists afterwards (partial folder, ``.name~tmp`` leftover, empty results root);
- it exits 0 or 1 and stderr holds anything but one ``vipopt: numerical failure`` line (for
  example a NumPy RuntimeWarning), or a run left anything but complete folders (each with its
  run.json) and no hidden entries in the results root.

Run the whole corpus and write ``results/fuzz_corpus.md``::

    PYTHONPATH=. python tests/corpus.py --cases 1200 --jobs 2
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import random
import re
import shutil
import signal
import sys
import tempfile
import time
import warnings
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = {name: (ROOT / "studies" / name).read_text() for name in ("paper_design.toml", "chosen_design.toml")}

_HEAD = '[study]\nkind = "{kind}"\ndesign = "design.toml"\nname = "{kind}_case"\n\n'

#: One cheap study per kind (a second or so when valid, on the paper's or the chosen design).
BASE_STUDIES = {
    "evaluate": "[evaluate]\nfreq_min_hz = 0.1\nfreq_max_hz = 1000.0\npoints = 20\n",
    "paper_reproduction": "[paper_reproduction]\nfig4_array_fundamentals_hz = [0.5, 1.0]\n"
                          "fig5_array_fundamental_hz = 1.0\nfig5_array_damping_ratios = [0.007, 0.02]\n"
                          "freq_min_hz = 0.1\nfreq_max_hz = 1000.0\npoints = 20\n",
    "attitude_loop": "[attitude_loop]\nfig6_damping_min = 0.0001\nfig6_damping_max = 0.02\nfig6_points = 2\n"
                     "threshold_fundamentals_hz = [1.02]\ndamping_search_min = 0.00001\ndamping_search_max = 0.5\n"
                     "map_fundamental_min_hz = 0.05\nmap_fundamental_max_hz = 5.0\nmap_damping_min = 0.0001\n"
                     "map_damping_max = 0.1\nmap_points = 2\nboundary_fundamentals = 1\n",
    "sweep": '[sweep]\nbackend = "serial"\n'
             'x = { parameter = "strut_stiffness_n_per_m", min = 1.0e5, max = 2.0e5, points = 3 }\n'
             'y = { parameter = "array_damping_ratio", values = [0.01, 0.02], scale = "linear" }\n',
    "boundary": '[boundary]\nbackend = "serial"\nscan_points = 3\nrtol = 0.01\n'
                'along = { parameter = "array_fundamental_hz", values = [0.5, 2.0] }\n'
                'search = { parameter = "array_damping_ratio", min = 1.0e-4, max = 0.1 }\n'
                'requirement = "all"\nfind = "min"\n',
    "optimize": '[optimize]\nobjective = "min_isolation_peak"\nstarts = 1\nseed = 1\n\n'
                '[optimize.variables.strut_stiffness_n_per_m]\nlower = 20000.0\nupper = 1000000.0\nscale = "log"\n\n'
                '[optimize.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.05\nscale = "log"\n',
    "pareto": '[pareto]\nobjective = "min_isolation_peak"\nepsilon = "min_gain_margin_db"\n'
              'epsilon_values = [6.0, 8.0]\nstarts = 1\ncompare_nsga2 = false\nnsga2_population = 8\n\n'
              '[pareto.variables.strut_stiffness_n_per_m]\nlower = 20000.0\nupper = 1000000.0\n\n'
              '[pareto.variables.array_damping_ratio]\nlower = 0.001\nupper = 0.05\n',
    "montecarlo": '[montecarlo]\nsamples = 8\nseed = 7\narray_frequency_rel_sigma = 0.05\n'
                  'array_damping_rel_sigma = 0.3\nbus_inertia_rel_sigma = 0.05\nstrut_stiffness_rel_tol = 0.05\n'
                  'strut_damping_rel_tol = 0.1\nchunk = 4\nbackend = "serial"\n',
    "simulate": "[simulate]\nduration_s = 0.2\nstep_s = 0.0005\ncontrol_step_s = 0.005\n"
                "initial_attitude_deg = [1.5, 1.5, 1.5]\njitter_window_s = 0.1\nhistory_step_s = 0.05\n"
                'fine_window_s = 0.1\nmountings = ["rigid", "vip"]\nphase_samples = 3\nseed = 0\n',
}
BASE_STUDIES = {kind: _HEAD.format(kind=kind) + text for kind, text in BASE_STUDIES.items()}

#: Kinds whose valid studies run with a stub in place of the solver (10 to 30 s each otherwise).
STUBBED = ("optimize", "pareto", "attitude_loop")
#: Kinds a design case runs its mutated design through.
CHEAP = ("evaluate", "sweep", "boundary", "montecarlo", "simulate")

REPLACEMENTS = ["-1", "0", "1", "2", "-1.0", "0.0", "1e300", "-1e300", "1e308", "1e-308", "5e-324", "nan", "-nan",
                "inf", "-inf", '"text"', '""', "[]", "[1.0]", "[[1.0, 2.0]]", "[1, \"a\"]", "{}", "{ a = 1 }",
                '{ parameter = "strut_stiffness_n_per_m" }', "true", "false", "1979-05-27T07:32:00Z", "07:32:00",
                '"' + "x" * 300 + '"', "0x10", "1_000", "1e15", "1e16", '["x", "x"]', '"sweep"', '"optimize"',
                '"array_damping_ratio"', '"strut_damping_n_s_per_m"', '"all"', '"processes"', "[[]]", "[{}]",
                "9223372036854775808", "-9223372036854775809"]

#: Counts with no upper bound before issue 12, and counts just above or at their limit, per kind.
COUNTS = {
    "evaluate": ["points = 1000000000", "points = 200001", "points = 1", "points = 2"],
    "paper_reproduction": ["points = 1000000000", "points = 200001", "points = 1"],
    "attitude_loop": ["map_points = 100000", "map_points = 71", "fig6_points = 1000000000",
                      "boundary_fundamentals = 1000000000000", "fig6_points = 2001"],
    "sweep": ['x = { parameter = "strut_stiffness_n_per_m", min = 2.0e4, max = 2.0e6, points = 100000 }\n'
              'y = { parameter = "strut_damping_n_s_per_m", min = 50.0, max = 1.0e4, points = 100000 }',
              'x = { parameter = "strut_stiffness_n_per_m", min = 2.0e4, max = 2.0e6, points = 100001 }',
              'x = { parameter = "strut_stiffness_n_per_m", min = 2.0e4, max = 2.0e6, points = 1000000000 }',
              "chunk = 1000000000", "workers = 1000000"],
    "boundary": ["scan_points = 1000000000000", "scan_points = 10001",
                 'scan_points = 13\nalong = { parameter = "array_fundamental_hz", min = 0.1, max = 2.0, points = 100000 }',
                 'scan_points = 5000\nalong = { parameter = "array_fundamental_hz", min = 0.1, max = 2.0, points = 1000 }'],
    "optimize": ["starts = 100000", "starts = 201", "spare_slots = 1000000000"],
    "pareto": ["starts = 100000", "epsilon_values = [" + ", ".join(["6.0"] * 300) + "]",
               "nsga2_population = 1000000000", "nsga2_min_evaluations = 1000000000000"],
    "montecarlo": ["samples = 1000000000", "samples = 1000001", "chunk = 1000000000"],
    "simulate": ["duration_s = 1e7", "phase_samples = 1000000000000", "duration_s = 1e300", "step_s = 1e-300",
                 "phase_samples = 100001", "duration_s = 2600.0"],
}

#: Study names that are no plain folder name (and two that are).
NAMES = ["a" * 300, "a" * 101, "a" * 100, "a\nb", "   ", "", "-rf", "-", "*", "~x", "~", ".hidden", "..", ".",
         "a b", "a/b", "../escape", "/abs", "a\\b", "a\tb", "ünïcode", "a\u202eb", "CON", "a:b", "a~tmp", "x" * 5000]

#: Values of ``design = ...`` in a study (files named here are made by the case).
DESIGN_PATHS = ['"zero.toml"', '"fifo.toml"', '"/dev/zero"', '"/dev/null"', '"/dev/stdin"', '"."', '""',
                '"missing.toml"', '"d\\u0000.toml"', '"study.toml"', '"binary.toml"', '"utf16.toml"',
                '"latin1.toml"', '"deep.toml"', '"' + "a" * 5000 + '.toml"', '"loop.toml"', '"dangling.toml"',
                '"folder"', "1", '["design.toml"]', '{ path = "design.toml" }', '"design.toml\\n"',
                '"design.toml "', '"~/design.toml"', '"bigint.toml"']

UNICODE = ["\x00", "\x01", "\x1b", "\x7f", "\u0085", "\xa0", "\u200b", "\u202e", "\u2028", "\ufeff", "\ufffd",
           "é", "ß", "Ω", "中", "😀", "\U0010ffff", "\u0301", "\r", "\t", "\\", '"', "'", "#", "=", "[", "{"]


class Link(str):
    """A symbolic link to this target."""


class Fifo:
    """A named pipe (opening it for reading blocks until a writer comes)."""


class Folder:
    """An empty folder."""


@dataclasses.dataclass
class Case:
    index: int
    operator: str
    target: str  # "design" or the study's kind
    detail: str
    files: dict  # name -> bytes | Link | Fifo | Folder
    commands: list  # argv lists; "{dir}" is replaced by the case folder


# ----------------------------------------------------------------------------------------------
# Mutations of TOML text
# ----------------------------------------------------------------------------------------------

def _statements(lines):
    """(first line, last line, key) of each ``key = value`` statement, multi-line arrays included."""
    out, i = [], 0
    while i < len(lines):
        m = re.match(r"^\s*([\w.\"-]+)\s*=", lines[i])
        if m is None:
            i += 1
            continue
        j, depth = i, 0
        while True:
            code = re.sub(r'"[^"]*"', "", lines[j].split("#")[0])
            depth += code.count("[") + code.count("{") - code.count("]") - code.count("}")
            if depth <= 0 or j == len(lines) - 1:
                break
            j += 1
        out.append((i, j, m.group(1)))
        i = j + 1
    return out


def _set_statement(text, kind, line):
    """``text`` with the statement of ``line``'s key replaced by ``line`` (or added to [kind])."""
    lines = text.splitlines()
    keys = {k.split("=")[0].strip() for k in line.splitlines()}
    for i, j, key in reversed(_statements(lines)):
        if key in keys:
            del lines[i:j + 1]
    at = lines.index(f"[{kind}]") + 1 if f"[{kind}]" in lines else len(lines)
    lines[at:at] = line.splitlines()
    return "\n".join(lines) + "\n"


def _replace_value(rng, text, value):
    lines = text.splitlines()
    i, j, key = rng.choice(_statements(lines))
    lines[i:j + 1] = [f"{lines[i].split('=')[0].rstrip()} = {value}"]
    return "\n".join(lines) + "\n", key


def _deep(rng):
    depth = rng.choice([5000, 5000, 1000, 100])
    if rng.random() < 0.5:
        return "[" * depth + "]" * depth, f"array {depth} deep"
    return "{ a = " * depth + "1" + " }" * depth, f"inline table {depth} deep"


def mutate_text(rng, text, operator, kind=None):
    """``(new text or bytes, detail)``: ``text`` changed by one operator."""
    lines = text.splitlines()
    stmts = _statements(lines)
    if operator == "value":
        value = rng.choice(REPLACEMENTS)
        new, key = _replace_value(rng, text, value)
        return new, f"{key} = {value[:40]}"
    if operator == "element":  # one number or string inside a value (an array entry, an inline-table entry)
        i, j, key = rng.choice(stmts)
        spans = [(i + k, m) for k, line in enumerate(lines[i:j + 1])
                 for m in re.finditer(r'-?\d[\d.eE+_-]*|"[^"]*"', line.split("=", 1)[-1] if k == 0 else line)]
        if not spans:
            return mutate_text(rng, text, "value", kind)
        n, m = rng.choice(spans)
        value = rng.choice(REPLACEMENTS)
        offset = len(lines[n].split("=", 1)[0]) + 1 if n == i and "=" in lines[n] else 0
        lines[n] = lines[n][:offset + m.start()] + value + lines[n][offset + m.end():]
        return "\n".join(lines) + "\n", f"{key}: {m.group()[:20]} -> {value[:40]}"
    if operator == "drop":
        i, j, key = rng.choice(stmts)
        del lines[i:j + 1]
        return "\n".join(lines) + "\n", f"dropped {key}"
    if operator == "rename":
        i, j, key = rng.choice(stmts)
        new_key = rng.choice([key + "_x", key.upper(), key.replace("_", "-"), "x", key[:-1] or "k",
                              rng.choice([k for _, _, k in stmts])])
        lines[i] = lines[i].replace(key, new_key, 1)
        return "\n".join(lines) + "\n", f"{key} -> {new_key}"
    if operator == "duplicate":
        i, j, key = rng.choice(stmts)
        lines[j + 1:j + 1] = lines[i:j + 1]
        return "\n".join(lines) + "\n", f"{key} twice"
    if operator == "syntax":
        i, j, key = rng.choice(stmts)
        how = rng.choice(["no =", "open [", "close ]", "open quote", "no value", "two =", "no newline"])
        if how == "no =":
            lines[i] = lines[i].replace("=", "", 1)
        elif how == "open [":
            lines[i] = lines[i].split("=")[0] + "= [" + lines[i].split("=", 1)[1]
        elif how == "close ]":
            lines[j] = lines[j] + "]"
        elif how == "open quote":
            lines[i] = lines[i].split("=")[0] + '= "' + lines[i].split("=", 1)[1]
        elif how == "no value":
            lines[i:j + 1] = [lines[i].split("=")[0] + "="]
        elif how == "two =":
            lines[i] = lines[i].replace("=", "= =", 1)
        else:
            lines[i] = lines[i] + " " + lines[i]
        return "\n".join(lines) + "\n", f"{key}: {how}"
    if operator == "section":
        headers = [n for n, line in enumerate(lines) if line.startswith("[")]
        n = rng.choice(headers)
        how = rng.choice(["drop", "rename", "duplicate", "array of tables", "plain table", "extra section",
                          "key before it", "dotted"])
        old = lines[n]
        if how == "drop":
            del lines[n]
        elif how == "rename":
            lines[n] = old.replace("]", "_x]", 1)
        elif how == "duplicate":
            lines.append(old)
            lines.append("a = 1")
        elif how == "array of tables":
            lines[n] = "[" + old + "]" if not old.startswith("[[") else old
        elif how == "plain table":
            lines[n] = old.replace("[[", "[").replace("]]", "]")
        elif how == "extra section":
            lines += ["", "[extra]", "a = 1"]
        elif how == "key before it":
            lines.insert(0, f"{old.strip('[]')} = 1")
        else:
            lines[n] = old.replace("]", ".inner]", 1)
        return "\n".join(lines) + "\n", f"{old} {how}"
    if operator == "table":  # a wrong-typed table in place of a value or a whole section
        value = rng.choice(["{ a = 1 }", "{}", '{ parameter = "x", min = 1, max = 2, points = 3 }', "[{ a = 1 }]",
                            '{ lower = 1.0, upper = 2.0 }', '{ "" = 1 }'])
        new, key = _replace_value(rng, text, value)
        return new, f"{key} = {value}"
    if operator == "truncate":
        data = text.encode()
        n = rng.randrange(len(data))
        return data[:n], f"cut at byte {n} of {len(data)}"
    if operator == "unicode":
        chars = "".join(rng.choice(UNICODE) for _ in range(rng.choice([1, 1, 3, 20])))
        strings = [m for m in re.finditer(r'"[^"\n]*"', text)]
        if strings and rng.random() < 0.6:
            m = rng.choice(strings)
            n = rng.randrange(m.start() + 1, m.end())
        else:
            n = rng.randrange(len(text))
        return text[:n] + chars + text[n:], f"{chars!r} at {n}"
    if operator == "deep":
        value, what = _deep(rng)
        new, key = _replace_value(rng, text, value)
        return new, f"{key} = {what}"
    if operator == "bigint":
        digits = rng.choice([5000, 4301, 4300, 400, 20])
        value = rng.choice(["", "-"]) + "9" * digits
        if rng.random() < 0.3:
            value = "1" + "0" * digits + ".0"  # a float of 5000 digits is inf
        new, key = _replace_value(rng, text, value)
        return new, f"{key} = {digits}-digit {'float' if '.' in value else 'integer'}"
    raise ValueError(operator)


WHOLE_FILES = ["zero", "fifo", "binary", "utf16", "latin1", "bom", "empty", "nul", "folder", "dangling", "loop",
               "crlf", "big", "null"]


def _whole_file(rng, text):
    """A file that is no UTF-8 TOML text, or no regular file."""
    how = rng.pick(WHOLE_FILES)
    if how == "zero":
        return Link("/dev/zero"), how
    if how == "null":
        return Link("/dev/null"), how
    if how == "fifo":
        return Fifo(), how
    if how == "binary":
        return bytes(rng.randrange(256) for _ in range(rng.choice([1, 64, 4096]))), how
    if how == "utf16":
        return text.encode(rng.choice(["utf-16", "utf-16-le", "utf-32"])), how
    if how == "latin1":
        n = rng.randrange(len(text))
        return text[:n].encode() + rng.choice(["# caf\xe9\n", "\xe9", "\xff\xfe"]).encode("latin-1") + text[n:].encode(), how
    if how == "bom":
        return b"\xef\xbb\xbf" + text.encode(), how
    if how == "empty":
        return b"", how
    if how == "nul":
        n = rng.randrange(len(text))
        return text[:n].encode() + b"\0" + text[n:].encode(), how
    if how == "folder":
        return Folder(), how
    if how == "dangling":
        return Link("nowhere/missing.toml"), how
    if how == "loop":
        return Link("SELF"), how
    if how == "crlf":  # valid
        return text.replace("\n", "\r\n").encode(), how
    return b"# " + b"x" * (4 * 1024 * 1024 + 10) + b"\n", how


def _helper_files(design_text):
    """The files ``design = "..."`` of a study may name."""
    deep = "[" * 5000 + "]" * 5000
    return {
        "zero.toml": Link("/dev/zero"), "fifo.toml": Fifo(), "binary.toml": bytes(range(256)) * 4,
        "utf16.toml": design_text.encode("utf-16"), "latin1.toml": design_text.encode() + "# caf\xe9\n".encode("latin-1"),
        "deep.toml": f"x = {deep}\n".encode(), "loop.toml": Link("loop.toml"), "dangling.toml": Link("gone/x.toml"),
        "folder": Folder(), "bigint.toml": design_text.replace("mass_kg = 82.8", "mass_kg = " + "9" * 5000).encode(),
    }


# ----------------------------------------------------------------------------------------------
# Cases
# ----------------------------------------------------------------------------------------------

#: Operator -> weight. Generic ones apply to design and study files; the rest are issue 12's kinds.
OPERATORS = {
    "value": 12, "element": 10, "drop": 6, "rename": 5, "duplicate": 3, "syntax": 4, "section": 4, "table": 3,
    "truncate": 4, "unicode": 6, "deep": 3, "bigint": 3, "file": 6, "design_path": 5, "name": 5, "nul": 3,
    "count": 6, "isolation_directions": 2, "huge": 4, "argv": 2,
}

_RUN = ["run", "{dir}/study.toml", "--results-dir", "{dir}/results", "--quiet"]
_CHECK = ["check", "{dir}/design.toml"]


def _design_values(rng):
    """Design values at or beyond the float limits, and repeated or unknown isolation directions."""
    return rng.pick([
        ("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]", "stiffness_n_per_m = 1e308"),
        ("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]",
         "stiffness_n_per_m = [1e308, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]"),
        ("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]",
         "stiffness_n_per_m = [1e15, 1e15, 1e15, 1e15, 1e15, 1e15]"),
        ("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]",
         "stiffness_n_per_m = [5e-324, 5e-324, 5e-324, 5e-324, 5e-324, 5e-324]"),
        ("damping_n_s_per_m = [800.0, 800.0, 800.0, 800.0, 800.0, 800.0]", "damping_n_s_per_m = 1e300"),
        ("damping_n_s_per_m = [800.0, 800.0, 800.0, 800.0, 800.0, 800.0]", "damping_n_s_per_m = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"),
        ("    [0.5, 0.0, 0.0],\n    [-0.25, 0.4330127018922193, 0.0],", "    [1e308, 0.0, 0.0],\n    [-0.25, 0.4330127018922193, 0.0],"),
        ("    [0.5, 0.0, 0.0],\n    [-0.25, 0.4330127018922193, 0.0],", "    [1e15, 1e15, 1e15],\n    [-0.25, 0.4330127018922193, 0.0],"),
        ("    [0.5, 0.0, 0.0],\n    [-0.25, 0.4330127018922193, 0.0],", "    [0.25, 0.4330127018922193, 0.0],\n    [-0.25, 0.4330127018922193, 0.0],"),
        ("joint_plane_separation_m = 0.35355339059327373", "joint_plane_separation_m = 1e308"),
        ("joint_plane_separation_m = 0.35355339059327373", "joint_plane_separation_m = 1e-300"),
        ("mass_kg = 82.8", "mass_kg = 1e308"),
        ("mass_kg = 82.8", "mass_kg = 5e-324"),
        ("mass_kg = 82.8", "mass_kg = 1e15"),
        ("    [9.47, 0.0, 0.0],", "    [1e308, 0.0, 0.0],"),
        ("    [9.47, 0.0, 0.0],", "    [-9.47, 0.0, 0.0],"),
        ("frequencies_hz = [1.02, 4.86, 6.35]", "frequencies_hz = [1e308, 4.86, 6.35]"),
        ("frequencies_hz = [1.02, 4.86, 6.35]", "frequencies_hz = [1e-300, 4.86, 6.35]"),
        ("frequencies_hz = [1.02, 4.86, 6.35]", "frequencies_hz = [6.35, 4.86, 1.02]"),
        ("frequencies_hz = [1.02, 4.86, 6.35]", "frequencies_hz = [1.02, 1.02, 1.02]"),
        ("rotor_speed_rpm = 6000.0", "rotor_speed_rpm = 1e308"),
        ("rotor_speed_rpm = 6000.0", "rotor_speed_rpm = 1e-300"),
        ("proportional_gain_n_m_per_rad = [2000.0, 2000.0, 2000.0]", "proportional_gain_n_m_per_rad = [1e15, 1e15, 1e15]"),
        ("derivative_gain_n_m_s_per_rad = [3200.0, 3200.0, 3200.0]", "derivative_gain_n_m_s_per_rad = [0.0, 0.0, 0.0]"),
        ("isolation_band_min_hz = 100.0", "isolation_band_min_hz = 1e308"),
        ("isolation_band_min_hz = 100.0", "isolation_band_min_hz = 5e-324"),
        ("torque_band_max_hz = 2.0", "torque_band_max_hz = 1e-300"),
        ("harmonic_numbers = [1.0]", "harmonic_numbers = [1e15]"),
        ("harmonic_numbers = [1.0]", "harmonic_numbers = [1.0, 2.0]"),
    ])


class _Random(random.Random):
    """random.Random whose first :meth:`pick` may be forced (the listed cases)."""

    forced = None

    def pick(self, options):
        if self.forced is None:
            return self.choice(options)
        value, self.forced = options[self.forced], None
        return value


_KINDS = list(BASE_STUDIES)
#: The first cases of every corpus: each of issue 12's bad inputs once, (operator, target, pick).
LISTED = ([("file", t, j) for j in range(len(WHOLE_FILES)) for t in ("design", _KINDS[j % len(_KINDS)])]
          + [("design_path", _KINDS[j % len(_KINDS)], j) for j in range(len(DESIGN_PATHS))]
          + [("name", _KINDS[j % len(_KINDS)], j) for j in range(len(NAMES))]
          + [("nul", t, j) for j, t in enumerate(["evaluate", "sweep", "simulate", "design"])]
          + [("count", kind, j) for kind in _KINDS for j in range(len(COUNTS[kind]))]
          + [("isolation_directions", "design", j) for j in range(8)]
          + [("argv", _KINDS[j % len(_KINDS)], j) for j in range(16)]
          + [("huge", "design", j) for j in range(29)])


def make_case(seed, index):
    """Case ``index`` of the corpus of ``seed``: first the :data:`LISTED` ones, then random ones."""
    rng = _Random(f"{seed}:{index}")
    operator = rng.choices(list(OPERATORS), weights=list(OPERATORS.values()))[0]
    base_design = rng.choice(list(DESIGNS))
    design = DESIGNS[base_design]
    forced_target = None
    if index < len(LISTED):
        operator, forced_target, rng.forced = LISTED[index]
    if forced_target is not None:
        target = forced_target
    elif operator in ("design_path", "name", "count", "argv"):
        target = rng.choice(list(BASE_STUDIES))
    elif operator in ("isolation_directions", "huge"):
        target = "design"
    else:
        target = rng.choice(["design"] * 4 + list(BASE_STUDIES))
    kind = rng.choice(CHEAP) if target == "design" else target
    study = BASE_STUDIES[kind]
    files, detail = {}, ""
    if operator == "file":
        new, detail = _whole_file(rng, design if target == "design" else study)
    elif operator == "design_path":
        value = rng.pick(DESIGN_PATHS)
        study = study.replace('design = "design.toml"', f"design = {value}")
        files.update(_helper_files(design))
        new, detail = study, f"design = {value[:40]}"
    elif operator == "name":
        name = rng.pick(NAMES)
        value = json.dumps(name, ensure_ascii=False) if rng.random() < 0.8 or index < len(LISTED) else "'" + name.replace("\n", "") + "'"
        new, detail = study.replace(f'name = "{kind}_case"', f"name = {value}"), f"name = {value[:40]}"
    elif operator == "nul":
        how = rng.pick(["design", "name", "kind", "raw"])
        if how == "design":
            new = study.replace('design = "design.toml"', 'design = "design.toml\\u0000x"')
        elif how == "name":
            new = study.replace(f'name = "{kind}_case"', 'name = "a\\u0000b"')
        elif how == "kind":
            new = study.replace(f'kind = "{kind}"', f'kind = "{kind}\\u0000"')
        else:
            new = (design if target == "design" else study).replace("=", "=\0", 1).encode()
        detail = {"design": 'design = "design.toml\\u0000x"', "name": 'name = "a\\u0000b"',
                  "kind": 'kind = "...\\u0000"', "raw": "a NUL byte in the file"}[how]
    elif operator == "count":
        line = rng.pick(COUNTS[kind])
        new, detail = _set_statement(study, kind, line), line[:200]
    elif operator == "isolation_directions":
        value = rng.pick(['["x", "x"]', '["rz", "x", "rz"]', "[]", '["X"]', '["w"]', '"x"', '["x", "y", "z", "rx", "ry", "rz", "x"]',
                            '["x"]'])
        new = re.sub(r"isolation_directions = \[[^\]]*\]", f"isolation_directions = {value}", design)
        detail = value
    elif operator == "huge":
        old, value = _design_values(rng)
        new, detail = design.replace(old, value, 1), value.strip()[:60]
    elif operator == "argv":
        new = study
    else:
        new, detail = mutate_text(rng, design if target == "design" else study, operator, kind)
    if target == "design" and operator not in ("design_path", "name", "count", "argv"):
        design = new
    else:
        study = new
    files["design.toml"] = design.encode() if type(design) is str else design
    files["study.toml"] = study.encode() if type(study) is str else study
    if target == "design":
        commands = [_CHECK, _RUN]
    elif operator == "argv":
        argv = rng.pick([["run", "{dir}/study.toml\0", "--results-dir", "{dir}/results"], ["run", "{dir}/study.toml", "--results-dir", "{dir}/results\0x"],
                           ["check", "{dir}/design.toml\0"], ["run", "{dir}/study.toml", "--results-dir", "{dir}/study.toml"],
                           ["run", "{dir}/study.toml", "{dir}/missing.toml", "--results-dir", "{dir}/results"],
                           ["check", "{dir}/zero.toml"], ["check", "{dir}/fifo.toml"],
                           ["run", "{dir}/fifo.toml", "--results-dir", "{dir}/results"],
                           ["run", "{dir}/zero.toml", "--results-dir", "{dir}/results"], ["plot", "{dir}/fifo.toml"],
                           ["plot", "{dir}"], ["evaluate", "{dir}/zero.toml"], ["certify", "{dir}/fifo.toml"],
                           ["run", "--results-dir", "{dir}/results"], ["frobnicate"], ["check"]])
        files.update(_helper_files(DESIGNS[base_design]))
        commands, detail = [argv], " ".join(argv).replace("{dir}/", "").replace("\0", "\\0")
    else:
        commands = [_RUN]
    return Case(index, operator, target if target == "design" else f"study:{kind}", detail, files, commands)


def make_corpus(n, seed=0):
    return [make_case(seed, i) for i in range(n)]


# ----------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------

class Hang(BaseException):
    """A command ran longer than its timeout (a BaseException, so main() does not catch it)."""


def write_files(case, folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name, content in case.files.items():
        p = folder / name
        if isinstance(content, Link):
            os.symlink(name if content == "SELF" else content, p)
        elif isinstance(content, Fifo):
            os.mkfifo(p)
        elif isinstance(content, Folder):
            p.mkdir()
        else:
            p.write_bytes(content)


@contextlib.contextmanager
def _captured():
    """stdout and stderr, Python's and the file descriptors', into one buffer each."""
    out, err = io.StringIO(), io.StringIO()
    saved = []
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    for fd, f in zip((1, 2), files):
        sys_stream = sys.stdout if fd == 1 else sys.stderr
        with contextlib.suppress(Exception):
            sys_stream.flush()
        saved.append(os.dup(fd))
        os.dup2(f.fileno(), fd)
    result = {}
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            yield result
    finally:
        for fd, s in zip((1, 2), saved):
            os.dup2(s, fd)
            os.close(s)
        for key, f, buf in (("stdout", files[0], out), ("stderr", files[1], err)):
            f.seek(0)
            result[key] = buf.getvalue() + f.read().decode("utf-8", "replace")
            f.close()


def _stub(kind):
    def run(study, out, quiet):
        (out / "stub.txt").write_text(f"{kind}: the solver is not run for a valid study in the corpus\n")
        return {}
    return run


def run_command(argv, timeout=60.0, stub=()):
    """``(exit code or "hang" or "exception", stdout, stderr, seconds)`` of ``vipopt.cli.main(argv)``."""
    from vipopt.cli import main
    from vipopt.studies import KINDS

    saved = {k: KINDS[k] for k in stub}
    for k in stub:
        KINDS[k] = dataclasses.replace(KINDS[k], run=_stub(k))

    def on_alarm(signum, frame):
        raise Hang()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    start = time.perf_counter()
    code = None
    try:
        # record=True: a warning is kept here even under pytest (which would take it otherwise) and
        # goes to stderr below, as the command line prints it
        with _captured() as streams, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            signal.setitimer(signal.ITIMER_REAL, timeout)
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse
                code = exc.code if isinstance(exc.code, int) else 2
            except Hang:
                code = "hang"
            except BaseException as exc:  # noqa: BLE001 - a traceback of the command line
                import traceback

                code = "exception"
                print(traceback.format_exc(), file=sys.stderr)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
                for w in caught:
                    print(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line).rstrip(),
                          file=sys.stderr)
    finally:
        signal.signal(signal.SIGALRM, previous)
        KINDS.update(saved)
        if "matplotlib.pyplot" in sys.modules:
            sys.modules["matplotlib.pyplot"].close("all")
    return code, streams["stdout"], streams["stderr"], time.perf_counter() - start


def _results_state(results):
    """"absent", "complete" (each folder has run.json, no hidden entry) or what is partial."""
    if not os.path.lexists(results):
        return "absent"
    if not results.is_dir():
        return "not a folder"
    entries = sorted(results.iterdir())
    if not entries:
        return "empty results root"
    hidden = [e.name for e in entries if e.name.startswith(".")]
    if hidden:
        return f"leftover {hidden[0]!r}"
    incomplete = [e.name for e in entries if not (e / "run.json").is_file()]
    if incomplete:
        return f"folder without run.json {incomplete[0]!r}"
    return "complete"


def classify(argv, code, err, before, after):
    """The defects of one command: a list of short strings (empty when it behaved)."""
    defects = []
    lines = err.splitlines()
    if code == "hang":
        return ["hang"]
    if code == "exception":
        return ["traceback (exception out of main)"]
    if "Traceback" in err:
        defects.append("traceback on stderr")
    if "internal error" in err:
        defects.append("internal error")
    if code == 3:
        defects.append("exit 3")
    elif code not in (0, 1, 2):
        defects.append(f"exit {code}")
    if code == 2:
        if len(lines) != 1 or not lines[0].startswith("vipopt: error: "):
            defects.append(f"exit 2 with {len(lines)} stderr lines")
        if after != before:
            defects.append(f"exit 2 wrote results ({after})")
    elif code in (0, 1):
        if not (not lines or (code == 1 and len(lines) == 1 and lines[0].startswith("vipopt: numerical failure: "))):
            defects.append("stderr output (warnings?)" if code == 0 else f"exit 1 with {len(lines)} stderr lines")
        if argv and argv[0] == "run" and after not in ("complete", before):
            defects.append(f"partial results ({after})")
        if argv and argv[0] == "run" and code == 0 and after != "complete":
            defects.append(f"exit 0 without a results folder ({after})")
    return defects


@dataclasses.dataclass
class Outcome:
    index: int
    operator: str
    target: str
    detail: str
    argv: list
    code: object
    stubbed: bool
    seconds: float
    defects: list
    stderr: str


def _is_valid_study(path):
    """Whether the study file loads (so an expensive kind would run its solver)."""
    from vipopt.errors import DesignError
    from vipopt.studies.spec import load_study

    def on_alarm(signum, frame):
        raise Hang()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, 20.0)
    try:
        with _captured(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_study(path)
        return True
    except (DesignError, Exception, Hang):  # the real run reports it
        return False
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_case(case, workdir, timeout=60.0):
    """The :class:`Outcome` of each command of ``case``, run in ``workdir/<index>`` (removed after)."""
    folder = Path(workdir) / f"case{case.index}"
    write_files(case, folder)
    outcomes = []
    try:
        for template in case.commands:
            argv = [a.replace("{dir}", str(folder)) for a in template]
            stub = ()
            if argv[:1] == ["run"] and "--results-dir" in argv:
                kind = case.target.split(":")[-1]
                study = folder / "study.toml"
                if case.target.startswith("study:") and kind in STUBBED and study.is_file() and _is_valid_study(study):
                    stub = (kind,)
            results = folder / "results"
            before = _results_state(results)
            code, _, err, seconds = run_command(argv, timeout, stub)
            defects = classify(argv, code, err, before, _results_state(results))
            outcomes.append(Outcome(case.index, case.operator, case.target, case.detail, template, code, bool(stub),
                                    round(seconds, 3), defects, err[-2000:]))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return outcomes


def run_corpus(indices, seed=0, timeout=60.0, workdir=None):
    """The outcomes of the cases ``indices`` of the corpus of ``seed``."""
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="vipopt-corpus-", dir=workdir) as tmp:
        for i in indices:
            outcomes += run_case(make_case(seed, i), tmp, timeout)
    return outcomes


def run_parallel(n, seed=0, jobs=2, timeout=60.0):
    """The outcomes of cases 0 to n - 1, in ``jobs`` processes (each runs every jobs-th case)."""
    import subprocess

    if jobs <= 1:
        return run_corpus(range(n), seed, timeout)
    with tempfile.TemporaryDirectory(prefix="vipopt-corpus-") as tmp:
        procs = []
        for k in range(jobs):
            out = Path(tmp) / f"shard{k}.json"
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                   "MPLBACKEND": "Agg"}
            procs.append((subprocess.Popen([sys.executable, __file__, "--shard", f"{k}/{jobs}", "--cases", str(n),
                                            "--seed", str(seed), "--timeout", str(timeout), "--json", str(out)],
                                           env=env), out))
        outcomes = []
        for p, out in procs:
            if p.wait() != 0:
                raise RuntimeError(f"corpus shard failed with exit {p.returncode}")
            outcomes += [Outcome(**o) for o in json.loads(out.read_text())]
    return sorted(outcomes, key=lambda o: o.index)


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------

def _outcome_label(o):
    if o.code == "hang":
        return "hang"
    if o.code == "exception":
        return "traceback"
    return f"exit {o.code}" + (" (solver stubbed)" if o.stubbed else "")


def summary(outcomes):
    """Counts for the report and the tests."""
    cases = {o.index for o in outcomes}
    return {
        "cases": len(cases),
        "commands": len(outcomes),
        "outcomes": Counter(_outcome_label(o) for o in outcomes),
        "defects": Counter(d for o in outcomes for d in o.defects),
        "defective_commands": sum(bool(o.defects) for o in outcomes),
        "tracebacks": sum(any("traceback" in d for d in o.defects) for o in outcomes),
        "exit3": sum(o.code == 3 for o in outcomes),
        "hangs": sum(o.code == "hang" for o in outcomes),
        "partial": sum(any(d.startswith(("partial", "exit 2 wrote")) for d in o.defects) for o in outcomes),
        "slowest_s": max((o.seconds for o in outcomes), default=0.0),
    }


#: What the corpus found (all fixed, each with a test in tests/test_input_limits.py that failed before).
FOUND = [
    "`design = \"loop.toml\"`, a symlink to itself: exit 3 (`Path.resolve` raised RuntimeError: Symlink loop); now "
    "the one line \"cannot read the design file (Too many levels of symbolic links)\" (vipopt/studies/spec.py).",
    "A newline in a path or key (`design = \"design.toml\\n\"`, a quoted key `\"a\\nb\" = 1`, a path argument): "
    "the error over two lines; now the path or key is quoted (vipopt/errors.py).",
    "`stiffness_n_per_m = 5e-324` (positive, so accepted): a NumPy RuntimeWarning (0 / 0 in the modal damping "
    "ratios) before the numerical-failure line of `vipopt check` (vipopt/analysis.py).",
    "The same design swept over 1e5 to 2e5 N/m (2-D sweep): the base-design marker at 5e-324 on the log axis, a "
    "matplotlib UserWarning on stderr; found with seed 1 (vipopt/studies/sweep.py).",
]


def report(outcomes, seed, wall_s, jobs):
    s = summary(outcomes)
    by_op = {}
    for o in outcomes:
        row = by_op.setdefault(o.operator, Counter())
        row["commands"] += 1
        row[_outcome_label(o).split(" (")[0]] += 1
        row["defects"] += bool(o.defects)
    by_cmd = {}
    for o in outcomes:
        row = by_cmd.setdefault(o.argv[0] if o.argv else "(none)", Counter())
        row[_outcome_label(o).split(" (")[0]] += 1
        row["defects"] += bool(o.defects)
    cases_per_op = Counter(o.operator for o in {o.index: o for o in outcomes}.values())
    targets = Counter(o.target for o in {o.index: o for o in outcomes}.values())
    cols = ["exit 0", "exit 1", "exit 2", "exit 3", "hang", "traceback", "defects"]
    lines = [
        "# Corpus of mutated design and study files (issue 12)", "",
        f"Generated by `PYTHONPATH=. python tests/corpus.py --cases {s['cases']} --seed {seed} --jobs {jobs}` "
        "(tests/corpus.py; the default suite runs the first cases, `pytest -m slow tests/test_corpus.py` all).", "",
        f"- seed: {seed}", f"- cases: {s['cases']} ({s['commands']} commands: `vipopt check` and `vipopt run`, in-process)",
        f"- wall time: {wall_s:.0f} s with {jobs} processes; slowest command {s['slowest_s']:.1f} s "
        f"(a command over the timeout counts as a hang)",
        f"- tracebacks: {s['tracebacks']}, exits 3: {s['exit3']}, hangs: {s['hangs']}, partial folders: {s['partial']}, "
        f"commands with any defect: {s['defective_commands']}", "",
        "## Outcomes (per command)", "", "| outcome | commands |", "|---|---|",
        *[f"| {k} | {v} |" for k, v in sorted(s["outcomes"].items())], "",
        "Optimize, pareto and attitude_loop studies that pass validation run with the solver replaced by a stub "
        "(\"solver stubbed\"): each would take 10 to 30 s.", "",
        "## Outcomes per subcommand", "", "| subcommand | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols),
        *[f"| {cmd} | " + " | ".join(str(row[c]) for c in cols) + " |" for cmd, row in sorted(by_cmd.items())], "",
        "`check` exits 1 when a requirement fails; `run` exits 1 on a numerical failure (one line, nothing written). "
        "A `run` that exits 0 left one complete folder (with run.json) and nothing else.", "",
        "## Per mutation operator", "", "| operator | cases | commands | " + " | ".join(cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
        *[f"| {op} | {cases_per_op[op]} | {row['commands']} | " + " | ".join(str(row[c]) for c in cols) + " |"
          for op, row in sorted(by_op.items())], "",
        "## Cases per target", "", "| target | cases |", "|---|---|",
        *[f"| {t} | {n} |" for t, n in sorted(targets.items())], "",
    ]
    lines += ["## Defects found while building the corpus (fixed)", "", *[f"- {f}" for f in FOUND], "",
              "Seeds 1 and 2 with 1500 cases each were run too while building it: seed 1 found the last defect above, "
              "seed 2 none.", ""]
    bad = [o for o in outcomes if o.defects]
    if bad:
        lines += ["## Defects", ""]
        lines += [f"- case {o.index} ({o.operator}, {o.target}, {o.detail!r}): {', '.join(o.defects)}; exit {o.code}; "
                  f"stderr {o.stderr.strip()[-300:]!r}" for o in bad]
    return "\n".join(lines) + "\n"


def main(argv=None):
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", type=int, default=1200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--shard", default=None, help="k/n: run every n-th case from k (internal)")
    p.add_argument("--json", default=None, help="write the outcomes as JSON (with --shard)")
    p.add_argument("--out", default=str(ROOT / "results" / "fuzz_corpus.md"))
    args = p.parse_args(argv)
    if args.shard:
        k, n = map(int, args.shard.split("/"))
        outcomes = run_corpus(range(k, args.cases, n), args.seed, args.timeout)
        Path(args.json).write_text(json.dumps([dataclasses.asdict(o) for o in outcomes]))
        return 0
    start = time.perf_counter()
    outcomes = run_parallel(args.cases, args.seed, args.jobs, args.timeout)
    text = report(outcomes, args.seed, time.perf_counter() - start, args.jobs)
    Path(args.out).write_text(text)
    print(text)
    return 0 if not summary(outcomes)["defective_commands"] else 1


if __name__ == "__main__":
    sys.exit(main())
