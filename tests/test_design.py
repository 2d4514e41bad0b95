import math
import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import design_from_dict, design_to_toml, load_design, paper_design
from vipopt.errors import DesignError


@pytest.fixture
def data():
    return tomllib.loads(design_to_toml(paper_design()))


def test_defaults_reproduce_the_paper():
    d = paper_design()
    assert_allclose(d.struts.stiffness_n_per_m, 150_000.0)
    assert_allclose(d.struts.damping_n_s_per_m, 800.0)
    assert d.payload.mass_kg == 82.8 and d.bus.mass_kg == 1120.75
    assert_allclose(np.diag(d.payload.inertia_kg_m2), [9.47, 9.47, 18.72])
    assert_allclose(d.bus.inertia_kg_m2, [[1364, -20, -10], [-20, 1164, -15], [-10, -15, 1255]])
    assert len(d.arrays) == 3
    for a in d.arrays:
        assert a.mass_kg == 40.25 and (a.span_m, a.width_m) == (2.3, 1.0)
        assert_allclose(a.frequencies_hz, [1.02, 4.86, 6.35])
        assert_allclose(a.damping_ratio, 0.007)
    # r_bf of Sect. 3.2 with r = 0.75 m
    r = 0.75
    assert_allclose(d.arrays[1].position_m, [-r * math.cos(math.radians(30)) ** 2,
                                             -r * math.cos(math.radians(30)) * math.sin(math.radians(30)), -0.55])


def test_paper_design_file_round_trips():
    d = load_design("studies/paper_design.toml")
    ref = paper_design()
    assert_allclose(d.struts.upper_joints_m, ref.struts.upper_joints_m)
    assert_allclose(d.arrays[2].rotation, ref.arrays[2].rotation)
    assert d.arrays[0].mode_kinds == ref.arrays[0].mode_kinds
    assert tomllib.loads(design_to_toml(d)) == tomllib.loads(design_to_toml(ref))


def test_scalar_or_per_strut_values(data):
    data["struts"]["stiffness_n_per_m"] = 2e5
    assert_allclose(design_from_dict(data).struts.stiffness_n_per_m, np.full(6, 2e5))
    data["struts"]["stiffness_n_per_m"] = [1e5, 2e5, 3e5, 1e5, 2e5, 3e5]
    assert_allclose(design_from_dict(data).struts.stiffness_n_per_m, [1e5, 2e5, 3e5, 1e5, 2e5, 3e5])


def test_zero_arrays(data):
    data["arrays"] = []
    assert design_from_dict(data).arrays == ()


def test_explicit_modal_matrices(data):
    a = data["arrays"][0]
    del a["mode_kinds"]
    a["frequencies_hz"] = [1.0, 3.0]
    a["damping_ratio"] = 0.01
    a["modal_momentum_sqrt_kg"] = [[3.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
    a["modal_angular_momentum_sqrt_kg_m"] = [[0.0, 0.0], [0.0, 1.0], [-5.0, -1.0]]
    d = design_from_dict(data)
    assert d.arrays[0].mode_kinds is None and d.arrays[0].mode_count == 2


def _refused(data, *fragments):
    with pytest.raises(DesignError) as info:
        design_from_dict(data, "bad.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("bad.toml: ")
    for fragment in fragments:
        assert fragment in msg, msg
    return msg


def test_missing_section(data):
    del data["bus"]
    _refused(data, "[bus]", "missing section")


def test_unknown_key_lists_allowed_keys(data):
    data["payload"]["colour"] = "red"
    _refused(data, "[payload] colour", "unknown key", "mass_kg", "inertia_kg_m2", "mass_centre_offset_m")


def test_wrong_unit_suffix(data):
    data["payload"]["mass_g"] = 82800.0
    del data["payload"]["mass_kg"]
    _refused(data, "[payload] mass_g", "wrong unit suffix", "mass_kg")
    data2 = tomllib.loads(design_to_toml(paper_design()))
    data2["struts"]["stiffness_kn_per_m"] = 150.0
    _refused(data2, "stiffness_n_per_m")


@pytest.mark.parametrize("section,key,value,expected", [
    ("payload", "mass_kg", -3.0, "positive"),
    ("bus", "mass_kg", 0.0, "positive"),
    ("struts", "stiffness_n_per_m", [1e5, 1e5, -1e5, 1e5, 1e5, 1e5], "positive"),
    ("struts", "stiffness_n_per_m", float("nan"), "finite"),
    ("payload", "inertia_kg_m2", [[1, 0, 0], [0, -1, 0], [0, 0, 1]], "positive definite"),
    ("payload", "inertia_kg_m2", [[1, 0], [0, 1]], "shape"),
    ("struts", "damping_n_s_per_m", [800.0, 800.0], "one value per strut"),
    ("bus", "base_platform_offset_m", [0, 0], "shape"),
    ("controller", "loop_model", "open", "coupled"),
    ("requirements", "isolation_directions", ["q"], "directions"),
])
def test_bad_values(data, section, key, value, expected):
    data[section][key] = value
    msg = _refused(data, f"[{section}] {key}", expected)
    assert "found" in msg


def test_bad_array_rotation_and_nan(data):
    data["arrays"][1]["rotation"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    _refused(data, "[arrays[1]] rotation", "rotation")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["arrays"][0]["frequencies_hz"] = [1.0, float("nan"), 3.0]
    _refused(data, "[arrays[0]] frequencies_hz", "finite")


def test_modal_participation_beyond_bus_mass_is_refused(data):
    data["bus"]["mass_kg"] = 60.0
    data["bus"]["inertia_kg_m2"] = [[50, 0, 0], [0, 50, 0], [0, 0, 50]]
    _refused(data, "positive definite mass matrix")


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(DesignError, match="cannot read"):
        load_design(tmp_path / "none.toml")
    p = tmp_path / "x.toml"
    p.write_text("[struts\n")
    with pytest.raises(DesignError, match="not valid TOML"):
        load_design(p)
