"""Study kind ``evaluate``: the requirement table, modes and transmissibility of one design."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..analysis import response_grid_hz
from ..design import DIRECTIONS
from ..plots import new_figure, plot_transmissibility, transmissibility_limits
from ..requirements import evaluate
from ..statespace import frequency_response
from ..structure import build_model
from ..schema import Field, require_increasing
from . import limits as L
from .report import evaluation_verdict, write_csv, write_json

__all__ = ["requirement_table", "write_transmissibility"]

NAME = "evaluate"
HELP = "requirements, modes and transmissibility of one design"

OPTIONS = (
    Field("freq_min_hz", "number", 1e-2, "positive",
          doc='Lowest frequency of the transmissibility table and figure.'),
    Field("freq_max_hz", "number", 1e3, "positive",
          doc='Highest frequency of the transmissibility table and figure.'),
    Field("points", "int", 1500, "positive", maximum=L.MAX_FREQUENCY_POINTS, cost=L.FREQUENCY_POINT,
          doc='Log-spaced frequencies of the table, before refinement around each lightly damped mode.'),
)


def parse(options, design, source, section):
    """Refuse a reversed frequency range."""
    require_increasing(options, "freq_min_hz", "freq_max_hz", source, section)
    return options


def requirement_table(evaluation):
    """The requirement rows of an evaluation as a DataFrame: name, group, unit, value, bounds,
    slack (to the binding bound), verdict and the frequency that sets the value."""
    return pd.DataFrame(
        [{"requirement": r.name, "group": r.group, "unit": r.unit, "value": r.value, "lower": r.lower,
          "upper": r.upper, "slack": r.slack, "passed": r.passed, "at_hz": r.freq_hz}
         for r in evaluation.requirements])


def write_transmissibility(model, requirements, freq_min_hz, freq_max_hz, points, stem, title):
    """|G_ii| of every direction on a grid refined at the poles: ``stem``.csv and ``stem``.png,
    the requirement regions drawn."""
    f = response_grid_hz(model, freq_min_hz, freq_max_hz, points)
    G = np.abs(np.diagonal(frequency_response(model, f), axis1=1, axis2=2))
    write_csv(pd.DataFrame({"freq_hz": f, **{f"transmissibility_{d}": G[:, i] for i, d in enumerate(DIRECTIONS)}}),
              stem.with_suffix(".csv"))
    fig, ax = new_figure()
    for i, d in enumerate(DIRECTIONS):
        plot_transmissibility(f, G[:, i], ax, label=d, limits=transmissibility_limits(requirements) if i == 0 else None)
    ax.legend(ncol=3)
    ax.set_title(title)
    fig.savefig(stem.with_suffix(".png"), dpi=130)


def run(study, out, quiet):
    design, o = study.design, study.options
    model = build_model(design)
    ev = evaluate(design, model)
    write_json(ev.to_json_dict(), out / "evaluation.json")
    write_csv(requirement_table(ev), out / "requirements.csv")
    write_transmissibility(model, design.requirements, o["freq_min_hz"], o["freq_max_hz"], o["points"],
                           out / "transmissibility", f"{study.name}: transmissibility, every direction")
    lines = [f"# {study.name}", "", f"Design: `{study.design_path.name}`. Feasible: **{ev.feasible}**.", "",
             "Slack: the distance to the bound that binds (positive when met), in the requirement's unit.", "",
             "| requirement | value | unit | lower | upper | slack | pass | at (Hz) |", "|---|---|---|---|---|---|---|---|"]
    for r in ev.requirements:
        lines.append(f"| {r.name} | {r.value:.5g} | {r.unit} | {r.lower:.4g} | {r.upper:.4g} | {r.slack:.4g} | "
                     f"{'yes' if r.passed else 'NO'} | {r.freq_hz:.4g} |")
    lines += ["", f"Limiting requirement (smallest slack relative to its limit): **{ev.limiting_requirement}**."]
    lines += ["", *[f"- Note: {d}." for d in ev.diagnoses]] if ev.diagnoses else []
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    return {"feasible": ev.feasible, "limiting_requirement": ev.limiting_requirement,
            "verdict": evaluation_verdict(ev)}
