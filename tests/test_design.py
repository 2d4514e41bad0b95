"""Design dataclasses: the paper defaults and the checks on construction."""

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import (
    Bus,
    CmgCluster,
    Controller,
    Design,
    Payload,
    Requirements,
    SolarArray,
    Struts,
    paper_design,
)
from vipopt.design_io import design_from_dict, design_to_toml
from vipopt.errors import DesignError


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


def test_array_fields_are_stored_as_float_arrays():
    p = Payload(mass_kg=80, inertia_kg_m2=[[9, 0, 0], [0, 9, 0], [0, 0, 18]], mass_centre_offset_m=[0, 0, 1])
    assert isinstance(p.mass_kg, float)
    assert p.inertia_kg_m2.dtype == float and p.mass_centre_offset_m.dtype == float
    assert isinstance(Design(arrays=list(paper_design().arrays)).arrays, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass_kg = 1.0


def _refused_in_code(build, *fragments):
    with pytest.raises(DesignError) as info:
        build()
    exc = info.value
    assert exc.source is None and "\n" not in str(exc)
    for fragment in fragments:
        assert fragment in str(exc), str(exc)
    return str(exc)


def _message_from_file(data):
    with pytest.raises(DesignError) as info:
        design_from_dict(data, "bad.toml")
    return str(info.value)


def test_payload_with_negative_mass_is_refused_as_in_a_file():
    msg = _refused_in_code(lambda: Payload(mass_kg=-3.0), "[payload] mass_kg", "expected positive values, found -3.0")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["payload"]["mass_kg"] = -3.0
    assert _message_from_file(data) == "bad.toml: " + msg


def test_with_struts_negative_stiffness_is_refused():
    _refused_in_code(lambda: paper_design().with_struts(-1.0), "[struts] stiffness_n_per_m", "positive values")
    _refused_in_code(lambda: paper_design().with_struts(damping_n_s_per_m=-1.0), "[struts] damping_n_s_per_m",
                     "non-negative")


def test_replace_with_a_non_spd_bus_inertia_is_refused():
    d = paper_design()
    _refused_in_code(lambda: dataclasses.replace(d.bus, inertia_kg_m2=np.diag([1.0, -1.0, 1.0])),
                     "[bus] inertia_kg_m2", "positive definite inertia matrix", "eigenvalues")
    _refused_in_code(lambda: d.replace(bus=dataclasses.replace(d.bus, inertia_kg_m2=[[1, 2, 0], [0, 1, 0], [0, 0, 1]])),
                     "[bus] inertia_kg_m2", "symmetric")


def test_struts_that_leave_a_mechanism_are_refused_as_in_a_file():
    """Three struts cannot fix six degrees of freedom."""
    s = paper_design().struts
    three = Struts(stiffness_n_per_m=s.stiffness_n_per_m[:3], damping_n_s_per_m=s.damping_n_s_per_m[:3],
                   upper_joints_m=s.upper_joints_m[:3], lower_joints_m=s.lower_joints_m[:3])
    msg = _refused_in_code(lambda: paper_design().replace(struts=three), "[struts]", "mechanism")
    data = tomllib.loads(design_to_toml(paper_design()))
    data["struts"] = {"upper_joints_m": s.upper_joints_m[:3].tolist(), "lower_joints_m": s.lower_joints_m[:3].tolist()}
    assert _message_from_file(data) == "bad.toml: " + msg


def test_modal_participation_beyond_the_bus_is_refused_in_code():
    bus = Bus(mass_kg=60.0, inertia_kg_m2=np.diag([50.0, 50.0, 50.0]))
    _refused_in_code(lambda: Design(bus=bus), "[arrays] / [bus]", "positive definite mass matrix")


def test_with_arrays_names_the_array_index():
    # 500 Hz fundamental puts the third mode at 500 x 6.35 / 1.02 Hz, above the 1000 Hz limit
    _refused_in_code(lambda: paper_design().with_arrays(fundamental_hz=500.0), "[arrays[0]] frequencies_hz",
                     "values at most 1000")
    _refused_in_code(lambda: paper_design().with_arrays(damping_ratio=1.5), "[arrays[0]] damping_ratio", "at most 1")


@pytest.mark.parametrize("section,key,value,fragment", [
    ("payload", "inertia_kg_m2", [[1.0, 0.0], [0.0, 1.0]], "shape (2, 2)"),
    ("payload", "mass_centre_offset_m", [0.0, math.nan, 0.0], "finite numbers"),
    ("bus", "mass_kg", 0.0, "positive"),
    ("bus", "base_platform_offset_m", [0.0, 0.0], "a list of 3 numbers"),
    ("struts", "damping_n_s_per_m", [800.0, 800.0], "one value per strut (6)"),
    ("struts", "lower_joints_m", [[0.0, 0.0, 0.0]] * 4, "6 joints, as many as upper_joints_m"),
    ("struts", "joint_plane_separation_m", "high", "a number"),
    ("controller", "loop_model", "open", "one of coupled, cascade"),
    ("controller", "derivative_gain_n_m_s_per_rad", [1.0, -1.0, 1.0], "non-negative"),
    ("requirements", "isolation_directions", ["q"], "directions"),
    ("requirements", "torque_band_max_hz", 2e3, "at most 1000"),
    ("cmg", "rotor_spin_inertia_kg_m2", [1.0, 1.0, 1.0, 1.0], "I_s <= 2 I_t"),
    ("cmg", "harmonic_amplitude_ratios", [1.0, 0.5], "one ratio per harmonic (1)"),
    ("cmg", "harmonic_numbers", [1.0, 1.0], "each harmonic once"),
    ("cmg", "steering_law", "moore_penrose", "one of singularity_robust, pseudo_inverse"),
])
def test_a_value_refused_in_code_is_refused_in_a_file_with_the_same_message(section, key, value, fragment):
    d = paper_design()
    msg = _refused_in_code(lambda: dataclasses.replace(getattr(d, section), **{key: value}), f"[{section}] {key}",
                           "expected", fragment, "found")
    data = tomllib.loads(design_to_toml(d))
    data[section][key] = value
    assert _message_from_file(data) == "bad.toml: " + msg


def test_array_checks_in_code():
    a = paper_design().arrays[0]
    _refused_in_code(lambda: dataclasses.replace(a, rotation=np.diag([1.0, 1.0, -1.0])), "[arrays] rotation",
                     "proper rotation")
    _refused_in_code(lambda: dataclasses.replace(a, mode_kinds=("bending",)), "[arrays] mode_kinds",
                     "one kind per mode (3)")
    _refused_in_code(lambda: dataclasses.replace(a, mode_kinds=("bending", "twist", "bending")), "mode kinds from")
    _refused_in_code(lambda: dataclasses.replace(a, damping_ratio=np.full(2, 0.01)), "[arrays] damping_ratio",
                     "one value per mode (3)")
    P = np.zeros((3, 3))
    _refused_in_code(lambda: dataclasses.replace(a, modal_momentum_sqrt_kg=P, modal_angular_momentum_sqrt_kg_m=P),
                     "[arrays] mode_kinds", "not both")
    _refused_in_code(lambda: dataclasses.replace(a, mode_kinds=None, modal_momentum_sqrt_kg=P),
                     "[arrays] modal_angular_momentum_sqrt_kg_m", "only one of them")
    assert dataclasses.replace(a, mode_kinds=None).mode_kinds == ("bending", "torsion", "bending")  # issue 13: defaults
    _refused_in_code(lambda: SolarArray(mode_kinds=None, modal_momentum_sqrt_kg=np.zeros((3, 2)),
                                        modal_angular_momentum_sqrt_kg_m=np.zeros((3, 2))),
                     "[arrays] modal_momentum_sqrt_kg", "a 3 x 3 matrix")


def test_other_sections_check_in_code():
    _refused_in_code(lambda: Controller(proportional_gain_n_m_per_rad=np.ones(2)), "one value per axis (3)")
    _refused_in_code(lambda: Requirements(isolation_directions=()), "[requirements] isolation_directions")
    _refused_in_code(lambda: CmgCluster(rotor_mass_kg=np.ones(3)), "[cmg] rotor_mass_kg", "one value per CMG (4)")
    _refused_in_code(lambda: Struts(upper_joints_m=np.zeros((0, 3))), "[struts] upper_joints_m", "shape (0, 3)")


def test_a_single_number_stands_for_every_strut_or_axis_in_code_as_in_a_file():
    import numpy as np

    from vipopt.design import Controller, Struts

    assert np.array_equal(Struts(stiffness_n_per_m=1e5).stiffness_n_per_m, np.full(6, 1e5))
    assert np.array_equal(Controller(proportional_gain_n_m_per_rad=1e3).proportional_gain_n_m_per_rad, np.full(3, 1e3))
    with pytest.raises(DesignError, match=r"\[struts\] damping_n_s_per_m: expected non-negative values"):
        Struts(damping_n_s_per_m=-1.0)
