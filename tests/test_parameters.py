"""Parameter values: set on a design and refused as the design file would refuse them."""

import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import paper_design
from vipopt.design_io import design_from_dict, design_to_toml
from vipopt.errors import DesignError
from vipopt.parameters import apply_parameters, validate_value


@pytest.mark.parametrize("name,value,detail", [
    ("strut_stiffness_n_per_m", -1.0, "([struts] stiffness_n_per_m: expected positive values, found [-1.0, "),
    ("strut_damping_n_s_per_m", -5.0, "([struts] damping_n_s_per_m: expected non-negative values"),
    ("array_fundamental_hz", 500.0, "([arrays[0]] frequencies_hz: expected values at most 1000, found"),
    ("array_damping_ratio", 2.0, "([arrays[0]] damping_ratio: expected values at most 1, found"),
    ("payload.mass_kg", -3.0, "([payload] mass_kg: expected positive values, found -3.0)"),
    ("arrays.span_m", 0.0, "([arrays[0]] span_m: expected positive values, found 0.0)"),
    ("bus.mass_kg", 20.0, "([arrays] / [bus]: expected a positive definite mass matrix"),
    ("requirements.torque_band_max_hz", 2e3, "([requirements] torque_band_max_hz: expected values at most 1000"),
])
def test_a_value_that_makes_the_design_invalid_is_refused(name, value, detail):
    with pytest.raises(DesignError) as info:
        validate_value(paper_design(), name, value, "s.toml", "[sweep] min")
    msg = str(info.value)
    assert msg.startswith(f"s.toml: [sweep] min: {name} = {value:g} makes the design invalid ("), msg
    assert detail in msg, msg


def test_apply_parameters_matches_editing_the_design_file():
    """Independent route: the same values written into the design file and read back."""
    d = paper_design()
    values = {"payload.mass_kg": 90.0, "controller.derivative_gain_n_m_s_per_rad": 3000.0,
              "arrays.mass_kg": 30.0, "struts.joint_plane_separation_m": 0.4, "strut_stiffness_n_per_m": 2e5,
              "array_fundamental_hz": 1.5}
    changed = apply_parameters(d, values)
    data = tomllib.loads(design_to_toml(d))
    data["payload"]["mass_kg"] = 90.0
    data["controller"]["derivative_gain_n_m_s_per_rad"] = [3000.0] * 3
    for a in data["arrays"]:
        a["mass_kg"] = 30.0
        a["frequencies_hz"] = (np.array(a["frequencies_hz"]) * 1.5 / min(a["frequencies_hz"])).tolist()
    data["struts"]["joint_plane_separation_m"] = 0.4
    data["struts"]["stiffness_n_per_m"] = 2e5
    expected = tomllib.loads(design_to_toml(design_from_dict(data)))
    found = tomllib.loads(design_to_toml(changed))
    assert found.keys() == expected.keys()
    for section in found:
        if section == "arrays":
            for a, b in zip(found[section], expected[section], strict=True):
                assert a.keys() == b.keys() and a["mode_kinds"] == b["mode_kinds"]
                for key in a.keys() - {"mode_kinds"}:
                    assert_allclose(a[key], b[key], rtol=1e-12)
        else:
            assert found[section] == expected[section]


def test_apply_parameters_names_its_source():
    with pytest.raises(DesignError, match=r"^points.csv: \[payload\] mass_kg: expected positive values"):
        apply_parameters(paper_design(), {"payload.mass_kg": -1.0}, "points.csv")


def test_a_point_the_design_refuses_is_a_row_with_its_status():
    import math

    import vipopt
    from vipopt.parameters import evaluate_points

    d = vipopt.paper_design()
    t = evaluate_points(d, ["strut_stiffness_n_per_m"], [[1e5], [-5.0], [2e5]], backend="serial")
    assert list(t.status.str.split(":").str[0]) == ["ok", "invalid", "ok"]
    assert "[struts] stiffness_n_per_m" in t.status.iloc[1]
    assert math.isnan(t.isolation_rz.iloc[1]) and not t.feasible.iloc[1]
    ev = vipopt.evaluate(d.with_struts(2e5))
    assert abs(t.isolation_rz.iloc[2] - next(r.value for r in ev.requirements if r.name == "isolation_rz")) < 1e-9


# ------------------------------------------------------------------------------------------------
# Factors on a matrix quantity: bus_inertia_scale, payload_inertia_scale (issue 13)
# ------------------------------------------------------------------------------------------------

def _scaled(d, section, factor):
    import dataclasses

    obj = getattr(d, section)
    return d.replace(**{section: dataclasses.replace(obj, inertia_kg_m2=factor * np.asarray(obj.inertia_kg_m2))})


def _assert_rows_match(table, designs):
    import math

    import vipopt

    for i, d in enumerate(designs):
        ev = vipopt.evaluate(d)
        assert table.status.iloc[i] == "ok"
        assert bool(table.feasible.iloc[i]) == ev.feasible
        for r in ev.requirements:
            found = table[r.column].iloc[i]
            if math.isinf(r.value):
                assert found == r.value
            else:
                assert found == pytest.approx(r.value, rel=1e-7, abs=1e-9), (i, r.name)


def test_bus_inertia_scale_in_the_batch_equals_the_single_path_on_the_scaled_design(monkeypatch):
    """evaluate_points varies the bus inertia in the batched evaluator (the single path is
    switched off here, so no point falls back to it) and agrees with vipopt.evaluate on the
    design whose bus inertia matrix is scaled by hand."""
    import vipopt.parameters as P

    def no_single(*args):
        raise AssertionError("a point fell back to the single-design path")

    monkeypatch.setattr(P, "_evaluate_single", no_single)
    d = paper_design()
    points = [[0.5, 1e5], [1.0, 1e5], [1.0, 2e5], [2.0, 2e5], [3.7, 6e4]]
    t = P.evaluate_points(d, ["bus_inertia_scale", "strut_stiffness_n_per_m"], points, backend="serial")
    monkeypatch.undo()
    _assert_rows_match(t, [_scaled(d, "bus", s).with_struts(k) for s, k in points])
    # the factor moves the attitude loop: a heavier bus has more gain margin at the same stiffness
    assert t.gain_margin_y_db.iloc[3] > t.gain_margin_y_db.iloc[2]
    assert t.gain_margin_y_db.iloc[0] < t.gain_margin_y_db.iloc[1]


def test_payload_inertia_scale_equals_the_single_path_on_the_scaled_design():
    from vipopt.parameters import evaluate_points

    d = paper_design()
    points = [[0.5, 1e5], [0.5, 3e5], [2.0, 1e5]]
    t = evaluate_points(d, ["payload_inertia_scale", "strut_stiffness_n_per_m"], points, backend="serial")
    _assert_rows_match(t, [_scaled(d, "payload", s).with_struts(k) for s, k in points])
    assert t.isolation_rz.iloc[0] > t.isolation_rz.iloc[2]  # a lighter payload rotates more


def test_inertia_scales_are_parameters_applied_to_the_whole_matrix():
    from vipopt.parameters import check_parameter, parameter_names

    assert {"bus_inertia_scale", "payload_inertia_scale"} <= set(parameter_names())
    assert check_parameter("bus_inertia_scale", "s.toml", "[sweep] x") == "bus_inertia_scale"
    d = paper_design()
    changed = apply_parameters(d, {"bus_inertia_scale": 1.5, "payload_inertia_scale": 0.8, "bus.mass_kg": 900.0})
    assert_allclose(changed.bus.inertia_kg_m2, 1.5 * d.bus.inertia_kg_m2, rtol=1e-15)
    assert_allclose(changed.payload.inertia_kg_m2, 0.8 * d.payload.inertia_kg_m2, rtol=1e-15)
    assert changed.bus.mass_kg == 900.0 and changed.payload.mass_kg == d.payload.mass_kg
    assert apply_parameters(d, {"bus_inertia_scale": 1.0}).bus.inertia_kg_m2.tolist() == d.bus.inertia_kg_m2.tolist()


@pytest.mark.parametrize("name,value,detail", [
    ("bus_inertia_scale", -1.0, "(bus_inertia_scale: expected a positive factor, found -1.0)"),
    ("payload_inertia_scale", 0.0, "(payload_inertia_scale: expected a positive factor, found 0.0)"),
    ("bus_inertia_scale", float("inf"), "expected a positive factor, found inf"),
    ("bus_inertia_scale", 1e-3, "([arrays] / [bus]: expected a positive definite mass matrix"),
])
def test_an_inertia_scale_the_design_refuses_is_refused(name, value, detail):
    with pytest.raises(DesignError) as info:
        validate_value(paper_design(), name, value, "s.toml", "[sweep] min")
    assert str(info.value).startswith(f"s.toml: [sweep] min: {name} = {value:g} makes the design invalid (")
    assert detail in str(info.value)


def test_a_sweep_over_the_bus_inertia_scale(tmp_path):
    from pathlib import Path

    import pandas as pd

    from vipopt.cli import main

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "design.toml").write_text((root / "studies" / "paper_design.toml").read_text())
    p = tmp_path / "s.toml"
    p.write_text('[study]\nkind = "sweep"\ndesign = "design.toml"\n\n[sweep]\n'
                 'x = { parameter = "bus_inertia_scale", min = 0.5, max = 2.0, points = 3 }\nbackend = "serial"\n')
    assert main(["run", str(p), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    folder = next((tmp_path / "r").iterdir())
    table = pd.read_csv(next(f for f in folder.glob("*.csv") if "bus_inertia_scale" in pd.read_csv(f).columns))
    assert table.bus_inertia_scale.tolist() == pytest.approx([0.5, 1.0, 2.0])
    assert (table.status == "ok").all()
    _assert_rows_match(table, [_scaled(paper_design(), "bus", s) for s in (0.5, 1.0, 2.0)])
