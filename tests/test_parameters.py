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
