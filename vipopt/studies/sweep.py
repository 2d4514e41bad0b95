"""Study kind ``sweep``: the requirement set over a 1-D or 2-D grid of design parameters.

::

    [sweep]
    x = { parameter = "strut_stiffness_n_per_m", min = 2e4, max = 1e6, points = 25 }
    y = { parameter = "array_damping_ratio", min = 1e-4, max = 0.05, points = 20 }

Every point gets every requirement's value, slack and verdict (the columns of
:mod:`vipopt.requirements`) and the feasibility, evaluated exactly (batched where the parameters
allow), on local processes by default or on a dask.distributed cluster. Axes are read by
:func:`vipopt.studies.axes.read_axis`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from ..errors import DesignError
from ..parameters import evaluate_points
from ..plots import axis_label, new_figure
from ..requirements import GROUPS, requirement_set
from .axes import BACKEND_OPTIONS, check_backend, read_axis
from ..schema import Field, check_count
from . import limits as L
from .report import requirements_from_json, write_csv

__all__ = ["run_sweep", "plot_sweep", "base_values"]

NAME = "sweep"
HELP = "1-D and 2-D grids over design parameters with every requirement's slack"

OPTIONS = (Field("x", "table", None), Field("y", "table", None)) + BACKEND_OPTIONS


def parse(o, design, source, section):
    """The options with ``axes``: the list of one or two :class:`~vipopt.studies.axes.Axis`."""
    if o["x"] is None:
        raise DesignError("expected an axis table x = { parameter, min, max, points }, found none", source,
                          f"[{section}] x")
    axes = [read_axis(o["x"], source, f"[{section}] x", design)]
    if o["y"] is not None:
        axes.append(read_axis(o["y"], source, f"[{section}] y", design))
        if axes[1].parameter == axes[0].parameter:
            raise DesignError(f"expected a parameter other than x's, found {axes[1].parameter!r}", source,
                              f"[{section}] y parameter")
    check_count(math.prod(len(a.values) for a in axes), L.MAX_DESIGN_EVALUATIONS,
                f"[{section}] {'x, y' if len(axes) == 2 else 'x'} points", source, L.DESIGN_EVALUATION)
    check_backend(o, source, section)
    return {**o, "axes": axes}


def run_sweep(design, axes, backend="processes", workers=0, scheduler_address="", chunk=32, quiet=True,
              source="<sweep>"):
    """Evaluate the requirement set on the grid of one or two axes.

    Returns
    -------
    pandas.DataFrame
        One row per grid point (x varies fastest), the columns of
        :func:`vipopt.parameters.evaluate_points`.
    """
    names = [a.parameter for a in axes]
    if len(axes) == 1:
        points = axes[0].values[:, None]
    else:
        Y, X = np.meshgrid(axes[1].values, axes[0].values, indexing="ij")
        points = np.column_stack([X.ravel(), Y.ravel()])
    return evaluate_points(design, names, points, source, backend, workers, scheduler_address, chunk, quiet,
                           desc="sweep")




#: The groups drawn as panels of a 1-D sweep (stability shows as the feasible shading).
_PANEL_GROUPS = tuple(g for g in GROUPS if g.name != "stability")
_GROUP_COLORS = {"isolation": "C0", "torque": "C1", "gain_margin": "C2", "stability": "C3"}


def _group_requirements(meta_requirements, group_name):
    return [r for r in requirement_set(requirements_from_json(meta_requirements)) if r.group == group_name]


def plot_sweep(table, meta, out):
    """Draw the sweep figures from its table (``meta``: the axes as in run.json)."""
    axes = meta["axes"]
    req = meta["requirements"]
    from matplotlib.lines import Line2D

    files = []
    base = meta.get("base_values", {})
    if len(axes) == 1:
        x = table[axes[0]["parameter"]].to_numpy(float)
        fig, panels = new_figure(1, 3, figsize=(15, 4.2))
        feas = table["feasible"].to_numpy(bool)
        for ax, g in zip(panels, _PANEL_GROUPS):
            for r in _group_requirements(req, g.name):
                ax.plot(x, table[r.column].to_numpy(float), ".-", label=r.member)
            if axes[0]["parameter"] == f"requirements.{g.limit}":  # the limit is the swept value itself
                ax.plot(x, x, "k--", lw=1, label="limit")
            else:
                ax.axhline(req[g.limit], color="k", ls="--", lw=1, label="limit")
            title = g.description + (f" ({g.unit})" if g.unit else "")
            ylo, yhi = ax.get_ylim()
            ax.fill_between(x, ylo, yhi, where=feas, color="g", alpha=0.10, lw=0, label="all requirements met")
            ax.set_ylim(ylo, yhi)
            if base.get(axes[0]["parameter"]) is not None:
                ax.axvline(base[axes[0]["parameter"]], color="k", lw=0.8, ls=":", label="base design")
            ax.set_xscale("log" if axes[0]["scale"] == "log" else "linear")
            ax.set_xlabel(axis_label(axes[0]["parameter"]))
            ax.set_title(title, fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"{meta['study']}: requirements along {axis_label(axes[0]['parameter'])}")
        fig.savefig(out / "sweep.png", dpi=130)
        files.append("sweep.png")
        return files
    xs, ys = np.asarray(axes[0]["values"]), np.asarray(axes[1]["values"])
    shape = (len(ys), len(xs))
    fig, ax = new_figure(1, 1, figsize=(8, 6))
    feas = table["feasible"].to_numpy(bool).reshape(shape)
    contours = min(shape) >= 2
    if contours:  # one cell per grid point: the shading is the grid's verdict, the lines interpolate
        from matplotlib.colors import ListedColormap

        ax.pcolormesh(xs, ys, feas.astype(float), shading="nearest", cmap=ListedColormap(["#f4d6d6", "#d6f0d6"]),
                      vmin=0, vmax=1)
    else:  # a single row or column of points: no area to shade
        X, Y = np.meshgrid(xs, ys)
        ax.scatter(X.ravel(), Y.ravel(), c=np.where(feas.ravel(), "#2a9d2a", "#d04040"), s=40)
    handles = []
    for g in GROUPS:
        color = _GROUP_COLORS[g.name]
        cols = [r.slack_column for r in _group_requirements(req, g.name) if r.slack_column in table.columns]
        if not cols:
            continue
        slack = np.min(np.column_stack([table[c].to_numpy(float) for c in cols]), axis=1).reshape(shape)
        finite = np.where(np.isfinite(slack), slack, np.where(slack > 0, 1e300, -1e300))
        if contours and np.nanmin(finite) < 0 < np.nanmax(finite):
            ax.contour(xs, ys, finite, levels=[0.0], colors=color, linewidths=1.8)
            handles.append(Line2D([], [], color=color, label=f"{g.name.replace('_', ' ')} limit"))
    base = meta.get("base_values", {})
    bx, by = base.get(axes[0]["parameter"]), base.get(axes[1]["parameter"])
    # marked where it lies on the grid (a base far outside, such as 5e-324 N/m, broke the log axis)
    if bx is not None and by is not None and xs.min() <= bx <= xs.max() and ys.min() <= by <= ys.max():
        ax.plot(bx, by, "k*", ms=12)
        handles.append(Line2D([], [], color="k", marker="*", ls="", ms=10, label="base design"))
    ax.set_xscale("log" if axes[0]["scale"] == "log" else "linear")
    ax.set_yscale("log" if axes[1]["scale"] == "log" else "linear")
    if contours:
        ax.set_xlim(xs.min(), xs.max())
        ax.set_ylim(ys.min(), ys.max())
    ax.set_xlabel(axis_label(axes[0]["parameter"]))
    ax.set_ylabel(axis_label(axes[1]["parameter"]))
    import matplotlib.patches as mpatches

    handles += [mpatches.Patch(color="#d6f0d6", label="feasible"), mpatches.Patch(color="#f4d6d6", label="infeasible")]
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.set_title(f"{meta['study']}: feasible region ({100 * feas.mean():.0f} % of the grid)")
    fig.savefig(out / "feasible_region.png", dpi=130)
    files.append("feasible_region.png")
    return files


def base_values(design, names):
    """The base design's value of each named parameter (a mean where it is per strut or axis)."""
    out = {}
    for name in names:
        if name == "strut_stiffness_n_per_m":
            v = design.struts.stiffness_n_per_m
        elif name == "strut_damping_n_s_per_m":
            v = design.struts.damping_n_s_per_m
        elif name == "array_fundamental_hz":
            v = min(float(np.min(a.frequencies_hz)) for a in design.arrays) if design.arrays else math.nan
        elif name == "array_damping_ratio":
            v = float(design.arrays[0].damping_ratio[0]) if design.arrays else math.nan
        else:
            section, key = name.split(".", 1)
            obj = design.arrays[0] if section == "arrays" and design.arrays else getattr(design, section, None)
            v = getattr(obj, key) if obj is not None and dataclasses.is_dataclass(obj) else math.nan
        value = float(np.mean(np.asarray(v, float)))
        out[name] = value if math.isfinite(value) else None
    return out


def _sweep_meta(study, axes):
    req = study.design.requirements
    return {"study": study.name, "axes": [a.to_json() for a in axes],
            "base_values": base_values(study.design, [a.parameter for a in axes]),
            "requirements": dataclasses.asdict(req)}


def run(study, out, quiet):
    o = study.options
    axes = o["axes"]
    table = run_sweep(study.design, axes, o["backend"], o["workers"], o["scheduler_address"], o["chunk"], quiet,
                      str(study.path))
    write_csv(table, out / "sweep.csv")
    meta = _sweep_meta(study, axes)
    plot_sweep(table, meta, out)
    lines = [f"# Sweep: {study.name}", "",
             f"Design `{study.design_path.name}`; {len(table)} points over "
             + " x ".join(f"{axis_label(a.parameter)} ({len(a.values)} values, {a.values.min():.4g} to "
                          f"{a.values.max():.4g}, {a.scale})" for a in axes) + ".",
             "Every point is evaluated with the full requirement set (exact band extrema, exact margins, "
             "closed-loop eigenvalues).", "",
             f"All requirements met at {int(table['feasible'].sum())} of {len(table)} points.", "",
             "| requirement | points passing |", "|---|---|"]
    for r in requirement_set(study.design.requirements):
        lines.append(f"| {r.name} | {int(table[r.pass_column].sum())} |")
    bad = table[table["status"] != "ok"]
    if len(bad):
        lines += ["", f"{len(bad)} of {len(table)} points could not be evaluated (status column), for example: "
                  f"{bad['status'].iloc[0]}"]
    if len(axes) == 1:
        x = table[axes[0].parameter].to_numpy(float)
        feas = table["feasible"].to_numpy(bool)
        if feas.any():
            runs = np.split(np.arange(len(x)), np.flatnonzero(np.diff(feas.astype(int))) + 1)
            spans = [f"{x[r[0]]:.4g} to {x[r[-1]]:.4g}" for r in runs if feas[r[0]]]
            lines += ["", f"Feasible grid points along {axis_label(axes[0].parameter)}: {'; '.join(spans)} (grid "
                      "resolution; the `boundary` kind finds the edges exactly)."]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return {"points": len(table), "feasible_points": int(table["feasible"].sum()), **meta}


def replot(out, run_info):
    """Redraw the sweep figures from sweep.csv."""
    return plot_sweep(pd.read_csv(out / "sweep.csv"), run_info, out)
