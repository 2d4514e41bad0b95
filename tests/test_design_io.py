import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import paper_design
from vipopt.design_io import design_from_dict, design_to_toml, load_design
from vipopt.errors import DesignError


@pytest.fixture
def data():
    return tomllib.loads(design_to_toml(paper_design()))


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


def test_construction_refusals_name_the_file_and_the_array_index(data):
    data["arrays"][1]["frequencies_hz"] = [1.0, 2.0, 2e3]
    msg = _refused(data, "[arrays[1]] frequencies_hz", "values at most 1000")
    assert msg == "bad.toml: [arrays[1]] frequencies_hz: expected values at most 1000, found [1.0, 2.0, 2000.0]"
    data = tomllib.loads(design_to_toml(paper_design()))
    data["arrays"][2]["mode_kinds"] = ["bending"]
    _refused(data, "[arrays[2]] mode_kinds", "one kind per mode (3)", "found 1 kinds")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["arrays"][0]["modal_momentum_sqrt_kg"] = [[0.0] * 3] * 3
    _refused(data, "[arrays[0]] modal_angular_momentum_sqrt_kg_m", "only one of them")


def test_a_mechanism_is_refused_with_the_file_name(data):
    data["struts"] = {"upper_joints_m": data["struts"]["upper_joints_m"][:3],
                      "lower_joints_m": data["struts"]["lower_joints_m"][:3]}
    _refused(data, "bad.toml: [struts]: expected struts that fix the payload", "mechanism")


def test_unknown_section_and_arrays_not_a_list(data):
    data["colour"] = {}
    _refused(data, "[colour]", "unknown section", "struts, payload")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["arrays"] = {"mass_kg": 1.0}
    _refused(data, "[arrays]", "expected an array of tables [[arrays]]")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["payload"] = 3.0
    _refused(data, "[payload]", "expected a table, found 3.0")


def test_strut_defaults_follow_the_number_of_joints(data):
    s = paper_design().struts
    data["struts"] = {"upper_joints_m": np.vstack([s.upper_joints_m, s.upper_joints_m[:2]]).tolist(),
                      "lower_joints_m": np.vstack([s.lower_joints_m, s.lower_joints_m[:2]]).tolist()}
    d = design_from_dict(data)
    assert_allclose(d.struts.stiffness_n_per_m, np.full(8, 150_000.0))
    assert_allclose(d.struts.damping_n_s_per_m, np.full(8, 800.0))
    data["struts"]["damping_n_s_per_m"] = [800.0] * 6
    _refused(data, "[struts] damping_n_s_per_m", "one value per strut (8)")


def test_explicit_modal_matrices_and_a_fourth_array_round_trip(data):
    a = dict(data["arrays"][0])
    del a["mode_kinds"]
    a["frequencies_hz"] = [1.0, 3.0]
    a["damping_ratio"] = [0.01, 0.02]
    a["modal_momentum_sqrt_kg"] = [[3.0, 1.0], [0.0, 0.0], [0.0, 0.0]]
    a["modal_angular_momentum_sqrt_kg_m"] = [[0.0, 0.0], [0.0, 1.0], [-5.0, -1.0]]
    data["arrays"].append(a)
    text = design_to_toml(design_from_dict(data))
    assert tomllib.loads(text) == data
    assert design_from_dict(tomllib.loads(text)).arrays[3].mode_count == 2
