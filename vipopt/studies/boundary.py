"""Study kind ``boundary``: a feasibility boundary traced by root-finding.

For every value of ``along``, the value of ``search`` at which a requirement (or all of them)
starts or stops holding::

    [boundary]
    along = { parameter = "array_fundamental_hz", min = 0.2, max = 3.0, points = 12 }
    search = { parameter = "array_damping_ratio", min = 1e-4, max = 0.1 }
    requirement = "all"   # or a group (isolation, torque, gain_margin, stability) or a name
    find = "min"          # "min": lowest value from which it holds up to search.max;
                          # "max": highest value up to which it holds from search.min

A scan brackets the last change of verdict, then vectorised bisection
(:func:`vipopt.boundary.trace_boundaries`) narrows every bracket at once.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..boundary import trace_boundaries
from ..errors import DesignError
from ..parameters import evaluate_points
from ..plots import axis_label, new_figure
from ..requirements import GROUPS, requirement_set
from .axes import BACKEND_OPTIONS, check_backend, read_axis
from ..schema import Field, check_count
from . import limits as L
from .report import verdict, write_csv

__all__ = ["requirement_selector", "plot_boundary"]

NAME = "boundary"
HELP = "feasibility boundary traced by root-finding along a parameter"

OPTIONS = (
    Field("along", "table", None,
          doc='Axis along which the boundary is traced: { parameter, min, max, points } or { parameter, values } (required).'),
    Field("search", "table", None,
          doc='Parameter searched at each along value: { parameter, min, max, scale } (required).'),
    Field("requirement", "string", "all",
          doc='What must hold: all, a group (isolation, torque, gain_margin, stability) or one requirement name.'),
    Field("find", "string", "min", choices=("min", "max"),
          doc='Which end of the feasible search range to report: its min or its max.'),
    Field("scan_points", "int", 13, "positive", maximum=L.MAX_SCAN_POINTS, cost=L.DESIGN_EVALUATION,
          doc='Scan points that bracket the last change of verdict before bisection.'),
    Field("rtol", "number", 1e-5, "positive",
          doc='Relative width of the bisection bracket at which the search stops.'),
) + BACKEND_OPTIONS


def requirement_selector(name, requirements):
    """The requirements that ``name`` selects (``"all"``, a group name or one requirement name),
    or None when it selects none."""
    reqs = requirement_set(requirements)
    if name == "all":
        return list(reqs)
    chosen = [r for r in reqs if name in (r.name, r.group)]
    return chosen or None


def parse(o, design, source, section):
    """The options with ``along`` and ``search`` as :class:`~vipopt.studies.axes.Axis` and
    ``selected``, the requirements the boundary is traced for."""
    for key in ("along", "search"):
        if o[key] is None:
            raise DesignError(f"expected an axis table {key} = {{ parameter, min, max"
                              f"{', points' if key == 'along' else ''} }}, found none", source, f"[{section}] {key}")
    along = read_axis(o["along"], source, f"[{section}] along", design)
    search = read_axis(o["search"], source, f"[{section}] search", design, need_points=False)
    if "values" in o["search"]:
        raise DesignError("expected min and max (the search is a root-finding, not a grid), found values", source,
                          f"[{section}] search values")
    if search.parameter == along.parameter:
        raise DesignError(f"expected a parameter other than along's, found {search.parameter!r}", source,
                          f"[{section}] search parameter")
    selected = requirement_selector(o["requirement"], design.requirements)
    if selected is None:
        names = [r.name for r in requirement_set(design.requirements)]
        raise DesignError(f"expected all, a group ({', '.join(g.name for g in GROUPS)}) or one of {', '.join(names)}, "
                          f"found {o['requirement']!r}", source, f"[{section}] requirement")
    if o["scan_points"] < 3:
        raise DesignError(f"expected at least 3 scan points, found {o['scan_points']}", source,
                          f"[{section}] scan_points")
    if not 1e-12 <= o["rtol"] < 0.1:
        raise DesignError(f"expected a relative tolerance from 1e-12 to 0.1, found {o['rtol']!r}", source,
                          f"[{section}] rtol")
    check_count(len(along.values) * o["scan_points"], L.MAX_DESIGN_EVALUATIONS, f"[{section}] scan_points",
                source, L.DESIGN_EVALUATION)
    check_backend(o, source, section)
    return {**o, "along": along, "search": search, "selected": selected}


def run(study, out, quiet):
    o = study.options
    along, search, selected = o["along"], o["search"], o["selected"]
    evaluator = _BoundaryEvaluator(study.design, along.parameter, search.parameter, selected, o, quiet,
                                   str(study.path))
    result = trace_boundaries(evaluator, along.values, search.values[0], search.values[-1], search.scale,
                              o["find"], o["scan_points"], o["rtol"], quiet)
    table = pd.DataFrame({along.parameter: along.values,
                          f"boundary_{search.parameter}": result["value"],
                          "status": result["status"],
                          "bracket_low": result["bracket_low"], "bracket_high": result["bracket_high"],
                          "evaluations": result["evaluations"],
                          "limiting_requirement": result["limiting"]})
    for i, a in enumerate(along.values):
        if float(a) in evaluator.failures:
            table.loc[i, "status"] = "evaluation_failed"
            table.loc[i, f"boundary_{search.parameter}"] = math.nan
            table.loc[i, "limiting_requirement"] = evaluator.failures[float(a)]
    write_csv(table, out / "boundary.csv")
    meta = {"study": study.name, "along": along.to_json(), "search": search.to_json(),
            "requirement": o["requirement"], "find": o["find"]}
    plot_boundary(table, meta, out)
    word = "lowest" if o["find"] == "min" else "highest"
    lines = [f"# Boundary: {study.name}", "",
             f"For each {axis_label(along.parameter)}, the {word} {axis_label(search.parameter)} in "
             f"[{search.values[0]:g}, {search.values[-1]:g}] at which `{o['requirement']}` "
             f"{'holds from there up to the top of the range' if o['find'] == 'min' else 'still holds, from the bottom of the range'}.",
             f"A {o['scan_points']}-point {search.scale} scan brackets the last change of verdict, then bisection "
             f"narrows the bracket to a relative width of {o['rtol']:g}; the reported value is the feasible end "
             f"of the bracket. Every evaluation is exact (batched across the {len(along.values)} boundary points).", "",
             f"| {axis_label(along.parameter)} | boundary | status | limiting requirement |", "|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {r[along.parameter]:.4g} | {r[f'boundary_{search.parameter}']:.5g} | {r.status} | "
                     f"{r.limiting_requirement} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    counts = table["status"].value_counts()
    text = ", ".join(f"{counts[s]} {s.replace('_', ' ')}" for s in ("found", "holds_everywhere", "never_holds",
                                                                      "evaluation_failed") if s in counts)
    return {"evaluations": int(table["evaluations"].sum()), **meta,
            "verdict": verdict(f"boundary over {len(table)} values of {along.parameter}: {text}")}


class _BoundaryEvaluator:
    """Feasibility of the selected requirements at (along, search) pairs, batched."""

    def __init__(self, design, along, search, selected, o, quiet, source):
        self.design, self.along, self.search, self.selected = design, along, search, selected
        self.o, self.quiet, self.source = o, quiet, source
        self.calls = 0
        self.failures = {}

    def table(self, a, s):
        self.calls += 1
        pts = np.column_stack([a, s])
        return evaluate_points(self.design, [self.along, self.search], pts, self.source, self.o["backend"],
                               self.o["workers"], self.o["scheduler_address"], self.o["chunk"], quiet=True)

    def holds(self, a, s):
        t = self.table(a, s)
        ok = np.logical_and.reduce([t[r.pass_column].to_numpy(bool) for r in self.selected])
        bad = (t["status"] != "ok").to_numpy()
        for i in np.flatnonzero(bad):  # an invalid or failed point is not a verdict on the requirement
            self.failures.setdefault(float(a[i]), str(t["status"].iloc[i]))
        return ok & ~bad, t

    def limiting(self, t, i):
        failing = [r.name for r in self.selected if not bool(t[r.pass_column].iloc[i])]
        return ", ".join(failing)


def plot_boundary(table, meta, out):
    """Draw the boundary curve from its table, feasible side shaded."""
    along, search = meta["along"], meta["search"]
    x = table[along["parameter"]].to_numpy(float)
    y = table[f"boundary_{search['parameter']}"].to_numpy(float)
    found = table["status"].to_numpy(str) == "found"
    fig, ax = new_figure(1, 1, figsize=(7.5, 5))
    lo, hi = search["values"][0], search["values"][-1]
    yy = np.where(table["status"] == "holds_everywhere", lo if meta["find"] == "min" else hi, y)
    if meta["find"] == "min":
        ax.fill_between(x, np.where(np.isnan(yy), hi, yy), hi, color="g", alpha=0.15, lw=0, label="requirement holds")
    else:
        ax.fill_between(x, lo, np.where(np.isnan(yy), lo, yy), color="g", alpha=0.15, lw=0, label="requirement holds")
    ax.plot(x[found], y[found], "o-", color="C0", label="boundary")
    never = table["status"].to_numpy(str) == "never_holds"
    if never.any():
        ax.plot(x[never], np.full(never.sum(), hi if meta["find"] == "min" else lo), "rx", ms=9,
                label="never holds in range")
    ax.set_xscale("log" if along["scale"] == "log" else "linear")
    ax.set_yscale("log" if search["scale"] == "log" else "linear")
    ax.set_ylim(lo, hi)
    ax.set_xlabel(axis_label(along["parameter"]))
    ax.set_ylabel(axis_label(search["parameter"]))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{meta['study']}: boundary of '{meta['requirement']}'")
    fig.savefig(out / "boundary.png", dpi=130)
    return ["boundary.png"]


def replot(out, run_info):
    """Redraw the boundary figure from boundary.csv."""
    return plot_boundary(pd.read_csv(out / "boundary.csv"), run_info, out)
