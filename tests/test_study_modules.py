"""The study wing's shared modules: study-file reading (spec), option parsing that returns parsed
values without touching its input, sweep axes, co-design variables, the paper's numbers and the
report helpers."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest

import vipopt
from vipopt.errors import DesignError
from vipopt.optimize import DesignVariable
from vipopt.studies import KINDS
from vipopt.studies.axes import read_axis
from vipopt.studies.paper import PAPER, paper_value
from vipopt.studies.paper_reproduction import array_summary
from vipopt.studies.report import jsonable
from vipopt.studies.spec import load_study
from vipopt.studies.variables import parse_codesign_options

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("path", sorted((ROOT / "studies").glob("*.toml")), ids=lambda p: p.stem)
def test_parsed_options_hold_no_private_keys(path):
    text = path.read_text()
    if "[study]" not in text:
        pytest.skip("a design file")
    study = load_study(path)
    assert not [k for k in study.options if k.startswith("_")]
    assert study.kind in KINDS and study.design_path.exists()


def test_parse_returns_new_options_and_leaves_its_input_alone():
    design = vipopt.paper_design()
    raw = {"objective": "min_isolation_peak", "variables": {"strut_stiffness_n_per_m": {"lower": 2e4, "upper": 1e6}}}
    before = copy.deepcopy(raw)
    parsed = parse_codesign_options(raw, design, "s.toml", "optimize")
    assert raw == before
    assert parsed["variables"] == [DesignVariable("strut_stiffness_n_per_m", 2e4, 1e6, "log", False)]
    sweep = KINDS["sweep"]
    o = {"x": {"parameter": "strut_stiffness_n_per_m", "min": 1e4, "max": 1e6, "points": 5}, "y": None,
         "backend": "serial", "workers": 0, "scheduler_address": "", "chunk": 32}
    before = copy.deepcopy(o)
    parsed = sweep.parse(o, design, "s.toml", "sweep")
    assert o == before and [a.parameter for a in parsed["axes"]] == ["strut_stiffness_n_per_m"]


def test_axis_values_and_refusals():
    design = vipopt.paper_design()
    a = read_axis({"parameter": "array_damping_ratio", "min": 1e-3, "max": 1e-1, "points": 3}, "s", "[sweep] x", design)
    np.testing.assert_allclose(a.values, [1e-3, 1e-2, 1e-1])
    with pytest.raises(DesignError, match=r"s: \[sweep\] x min: expected a positive min on a log scale"):
        read_axis({"parameter": "array_damping_ratio", "min": 0.0, "max": 0.1, "points": 3}, "s", "[sweep] x", design)
    with pytest.raises(DesignError, match="makes the design invalid"):
        read_axis({"parameter": "payload.mass_kg", "values": [-1.0, 2.0], "scale": "linear"}, "s", "[sweep] x",
                  design)


def test_paper_numbers_are_cited_and_in_si():
    assert all(v.source for v in PAPER.values())
    assert paper_value("table1_gain_margin_z_db") == 23.7            # Table 1, z-rotation
    assert paper_value("jitter_ratio") == pytest.approx(0.061)       # Sect. 4: "6.1 %"
    assert paper_value("fig6_unstable_below_damping_ratio") == 0.001  # Sect. 3.2: "0.1 %"
    assert all(v.unit != "%" for v in PAPER.values())


def test_summaries_describe_the_design_they_ran_on():
    design = vipopt.paper_design().with_arrays(fundamental_hz=0.4, damping_ratio=0.02)
    assert array_summary(design) == "3 arrays at 0.4/1.91/2.49 Hz, 2 % damping"
    assert array_summary(design.without_array_flexibility()) == "no flexible arrays"


def test_jsonable_turns_numpy_and_infinities_into_json():
    out = jsonable({"a": np.float64(math.inf), "b": np.arange(2), "c": (np.bool_(True), np.int64(3))})
    assert out == {"a": None, "b": [0, 1], "c": [True, 3]}
