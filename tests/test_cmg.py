import dataclasses
import math
import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt import cmg
from vipopt.design import CmgCluster, paper_design
from vipopt.design_io import design_from_dict, design_to_toml
from vipopt.errors import DesignError


def _general_cluster():
    """Every term of Eqs. 5-6 switched on: axial offsets, tilt about x and y, two harmonics."""
    return dataclasses.replace(
        CmgCluster(),
        rotor_mass_centre_offset_m=np.array([[5e-7, 2e-7, 1e-3], [-3e-7, 4e-7, -2e-3], [1e-7, 0.0, 0.0], [0.0, 6e-7, 5e-4]]),
        principal_axis_misalignment_rad=np.array([[8e-5, 3e-5, 0.2], [0.0, -5e-5, 0.0], [2e-5, 2e-5, 0.0], [1e-4, 0, 0]]),
        rotor_phase_deg=np.array([10.0, 77.0, 200.0, 300.0]),
        harmonic_numbers=np.array([1.0, 2.37]), harmonic_amplitude_ratios=np.array([1.0, 0.4]))


def test_phasors_equal_eqs_5_6_evaluated_literally():
    c = _general_cluster()
    delta = np.array([0.3, -0.2, 0.5, 1.0])
    t = np.linspace(0.0, 0.05, 501)
    direct = cmg.imbalance_wrench(c, delta, t)
    D = cmg.imbalance_phasors(c, delta)
    w = c.rotor_speed_rad_s * c.harmonic_numbers
    assert_allclose(np.real(np.exp(1j * np.outer(t, w)) @ D), direct, atol=1e-12 * np.abs(direct).max())


def test_single_rotor_analytic_amplitudes():
    # one rotor at o_u: static imbalance gives |F| = U_s Omega^2 normal to the spin axis,
    # dynamic imbalance |T| = (I_s - I_t) sin(2 alpha) / 2 Omega^2 (rotating-unbalance textbook forms)
    base = CmgCluster()
    W = base.rotor_speed_rad_s
    c = dataclasses.replace(base, positions_m=np.zeros((4, 3)),
                            rotor_mass_centre_offset_m=np.array([[1e-6, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]),
                            principal_axis_misalignment_rad=np.zeros((4, 3)))
    t = np.linspace(0, 0.01, 201)
    F = cmg.imbalance_wrench(c, np.zeros(4), t)
    assert_allclose(np.linalg.norm(F[:, 0:3], axis=1), 5.0 * 1e-6 * W**2, rtol=1e-12)
    assert_allclose(F[:, 0:3] @ cmg.spin_axes(c, np.zeros(4))[0], 0.0, atol=1e-12)
    assert_allclose(F[:, 3:6], 0.0, atol=1e-12)
    a = 1e-4
    c = dataclasses.replace(c, rotor_mass_centre_offset_m=np.zeros((4, 3)),
                            principal_axis_misalignment_rad=np.array([[0, a, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]))
    T = cmg.imbalance_wrench(c, np.zeros(4), t)
    Ud = (base.rotor_spin_inertia_kg_m2[0] - base.rotor_transverse_inertia_kg_m2[0]) * 0.5 * math.sin(2 * a)
    assert_allclose(np.linalg.norm(T[:, 3:6], axis=1), Ud * W**2, rtol=1e-9)
    assert_allclose(c.dynamic_imbalance_kg_m2[0], Ud)


def test_default_imbalance_is_the_documented_typical_value():
    c = CmgCluster()
    assert_allclose(c.static_imbalance_kg_m, 2.8e-6)
    assert_allclose(c.dynamic_imbalance_kg_m2, 7.7e-7)
    assert_allclose(c.rotor_momentum_n_m_s, 15.0)
    assert c.disturbance_freq_max_hz == pytest.approx(100.0)


def test_jacobian_is_the_derivative_of_the_momentum():
    c = CmgCluster()
    d = np.array([0.4, -1.1, 2.0, 0.3])
    eps = 1e-6
    fd = np.stack([(cmg.cluster_momentum(c, d + eps * e) - cmg.cluster_momentum(c, d - eps * e)) / (2 * eps)
                   for e in np.eye(4)], axis=1)
    assert_allclose(fd, cmg.jacobian(c, d) * 15.0, atol=1e-7)
    # zero momentum at delta = 0; det(A A^T) = 16 cos^4 b sin^2 b there (Wie 2008, pyramid)
    assert_allclose(cmg.cluster_momentum(c, np.zeros(4)), 0.0, atol=1e-12)
    A = cmg.jacobian(c, np.zeros(4))
    b = math.radians(54.73)
    assert np.linalg.det(A @ A.T) == pytest.approx(16 * math.cos(b) ** 4 * math.sin(b) ** 2, rel=1e-12)


def test_steering_delivers_the_command_and_respects_limits():
    c = CmgCluster()
    d = np.array([0.2, 0.1, -0.3, 0.05])
    cmd = np.array([3.0, -2.0, 1.0])
    rates, m, limited = cmg.steering_rates(dataclasses.replace(c, steering_law="pseudo_inverse"), d, cmd)
    assert not limited and m > 0.1
    assert_allclose(15.0 * cmg.jacobian(c, d) @ rates, cmd, rtol=1e-12)
    # rate limit: the whole vector scaled, direction kept
    big = 1e3 * cmd
    r_lim, _, limited = cmg.steering_rates(dataclasses.replace(c, steering_law="pseudo_inverse"), d, big)
    assert limited and np.abs(r_lim).max() == pytest.approx(3.0)
    assert_allclose(r_lim / np.linalg.norm(r_lim), rates / np.linalg.norm(rates), rtol=1e-12)
    # at the elliptic singularity (-90, 0, 90, 0) the SR inverse stays finite
    sing = np.radians([-90.0, 0.0, 90.0, 0.0])
    r_sr, m, _ = cmg.steering_rates(dataclasses.replace(c, max_gimbal_rate_rad_s=1e9), sing, np.array([1.0, 0, 0]))
    assert m < 1e-12 and np.all(np.isfinite(r_sr)) and np.abs(r_sr).max() < 1e3


def _data():
    return tomllib.loads(design_to_toml(paper_design()))


def test_cmg_section_is_optional_and_round_trips():
    data = _data()
    del data["cmg"]
    without = design_from_dict(data)
    assert tomllib.loads(design_to_toml(without))["cmg"] == tomllib.loads(design_to_toml(paper_design()))["cmg"]
    d = design_from_dict(_data())
    assert tomllib.loads(design_to_toml(d)) == _data()


@pytest.mark.parametrize("key,value,fragments", [
    ("steering_law", "moore_penrose", ("[cmg] steering_law", "singularity_robust", "moore_penrose")),
    ("rotor_speed_rad_s", 628.0, ("[cmg] rotor_speed_rad_s", "wrong unit suffix", "rotor_speed_rpm")),
    ("rotor_mass_kg", [5.0, 5.0], ("[cmg] rotor_mass_kg", "one value per CMG")),
    ("positions_m", [[0, 0, 0]], ("[cmg] positions_m", "4 [x, y, z] rows")),
    ("harmonic_amplitude_ratios", [1.0, 0.5], ("[cmg] harmonic_amplitude_ratios", "one ratio per harmonic")),
    ("rotor_spin_inertia_kg_m2", 1.0, ("[cmg] rotor_spin_inertia_kg_m2", "I_s <= 2 I_t")),
    ("skew_angle_deg", -5.0, ("[cmg] skew_angle_deg", "positive")),
])
def test_bad_cmg_values_are_refused(key, value, fragments):
    data = _data()
    if key == "rotor_speed_rad_s":
        del data["cmg"]["rotor_speed_rpm"]
    data["cmg"][key] = value
    with pytest.raises(DesignError) as info:
        design_from_dict(data, "bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: ") and "\n" not in msg
    for f in fragments:
        assert f in msg, msg


def test_imbalance_wrench_is_minus_the_rate_of_change_of_rotor_momentum():
    """Independent of Eqs. 5-6 as coded: each rotor as a rigid body (mass centre, central inertia
    with its tilted principal axes) spinning at Omega; the wrench on the payload about o_u is
    -dP/dt and -dL/dt, by central differences, with every imbalance term and lever arm non-zero."""
    import dataclasses
    import math

    from vipopt import cmg
    from vipopt.design import CmgCluster

    c = dataclasses.replace(
        CmgCluster(),
        rotor_mass_centre_offset_m=np.array([[5e-7, 2e-7, 1e-3], [-3e-7, 4e-7, -2e-3], [1e-7, 0.0, 0.0],
                                             [0.0, 6e-7, 5e-4]]),
        principal_axis_misalignment_rad=np.array([[8e-5, 3e-5, 0.2], [0.0, -5e-5, 0.0], [2e-5, 2e-5, 0.0],
                                                  [1e-4, 0, 0]]),
        rotor_phase_deg=np.array([10.0, 77.0, 200.0, 300.0]))
    delta = np.array([0.3, -0.2, 0.5, 1.0])
    g, s, W = cmg.gimbal_axes(c), cmg.spin_axes(c, delta), c.rotor_speed_rad_s

    def rz(p):
        return np.array([[math.cos(p), -math.sin(p), 0], [math.sin(p), math.cos(p), 0], [0, 0, 1]])

    def momenta(t):
        L, P = np.zeros(3), np.zeros(3)
        for i in range(4):
            R = np.stack([g[i], np.cross(s[i], g[i]), s[i]], axis=1) @ rz(math.radians(c.rotor_phase_deg[i]) + W * t)
            rho, m = c.rotor_mass_centre_offset_m[i], c.rotor_mass_kg[i]
            tilt = cmg._small_rotation(c.principal_axis_misalignment_rad[i])
            I_cm = R @ tilt @ np.diag([c.rotor_transverse_inertia_kg_m2[i]] * 2 + [c.rotor_spin_inertia_kg_m2[i]]) \
                @ tilt.T @ R.T
            omega = W * s[i]
            v = np.cross(omega, R @ rho)
            L += m * np.cross(c.positions_m[i] + R @ rho, v) + I_cm @ omega
            P += m * v
        return L, P

    ts, h = np.linspace(0, 0.01, 7), 1e-7
    ref = []
    for t in ts:
        (L1, P1), (L0, P0) = momenta(t + h), momenta(t - h)
        ref.append(np.concatenate([-(P1 - P0) / (2 * h), -(L1 - L0) / (2 * h)]))
    ref = np.array(ref)
    lib = cmg.imbalance_wrench(c, delta, ts)
    assert np.abs(lib[:, :3] - ref[:, :3]).max() <= 1e-6 * np.abs(ref[:, :3]).max()
    assert np.abs(lib[:, 3:] - ref[:, 3:]).max() <= 1e-6 * np.abs(ref[:, 3:]).max()
