import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from vipopt.cmg import imbalance_phasors
from vipopt.design import paper_design
from vipopt.errors import DesignError
from vipopt.simulation import (euler_deg_from_quaternion, harmonic_rate_response, linear_plant,
                             quaternion_from_euler_deg, simulate)
from vipopt.structure import build_model, first_order

ROOT = Path(__file__).resolve().parents[1]


def _independent_rate_phasors(design, M, C, K, U, bus, delta, controller):
    """Bus-rate phasors at each harmonic from the first-order form (Eq. 13), PID closed by hand.

    Independent of vipopt.simulation: state [x, x', int theta_b], (i w I - A_cl) X = B_cl D.
    """
    cl = design.cmg
    ctrl = design.controller
    kp, ki, kd = (np.diag(np.asarray(v, float)) for v in (ctrl.proportional_gain_n_m_per_rad,
                                                          ctrl.integral_gain_n_m_per_rad_s,
                                                          ctrl.derivative_gain_n_m_s_per_rad))
    n = M.shape[0]
    A, B = first_order(M, C, K, U)
    Acl = np.zeros((2 * n + 3, 2 * n + 3))
    Acl[:2 * n, :2 * n] = A
    Bc = B[:, 3:6]
    if controller:
        Acl[:2 * n, bus] -= Bc @ kp
        Acl[:2 * n, n + bus] -= Bc @ kd
        Acl[:2 * n, 2 * n:] -= Bc @ ki
    Acl[2 * n:, bus] = np.eye(3)
    Bcl = np.vstack([B, np.zeros((3, 6))])
    D = imbalance_phasors(cl, delta)
    out = []
    for k, w in enumerate(cl.rotor_speed_rad_s * cl.harmonic_numbers):
        X = np.linalg.solve(1j * w * np.eye(2 * n + 3) - Acl, Bcl @ D[k])
        out.append(X[n + bus])
    return np.array(out)


def _vip_matrices(design):
    m = build_model(design)
    return m.M, m.C, m.K, m.U, np.arange(9, 12)


def _rel(a, b):
    return np.abs(a - b) / np.abs(b)


@pytest.fixture(scope="module")
def steady_runs():
    """Zero initial error: the rate is the disturbance response from the start (3 s, cheap)."""
    d = paper_design()
    return d, {m: simulate(d, 3.0, mounting=m, initial_attitude_deg=(0, 0, 0)) for m in ("vip", "rigid")}


def test_vip_jitter_agrees_with_the_frequency_domain(steady_runs):
    # item 5 of the issue: time simulation against |H(j Omega)| D from the linear model
    d, runs = steady_runs
    res = runs["vip"]
    sim = res.jitter(2.0).phasors_rad_s
    delta = res.gimbal_angles_rad[-1]
    for controller in (True, False):
        ref = _independent_rate_phasors(d, *_vip_matrices(d), delta, controller)
        assert np.all(_rel(sim, ref) < 0.02), (controller, sim, ref)
        # the library's second-order solve equals the first-order one
        _, lib = harmonic_rate_response(d, "vip", delta, controller=controller)
        assert_allclose(lib, ref, rtol=1e-8)
    assert np.abs(sim).max() > 1e-8  # the check compares something


def test_rigid_jitter_agrees_with_the_frequency_domain(steady_runs):
    d, runs = steady_runs
    res = runs["rigid"]
    p = linear_plant(d, "rigid")
    sim = res.jitter(2.0).phasors_rad_s
    ref = _independent_rate_phasors(d, p.M, p.C, p.K, p.U, p.bus_rotation, res.gimbal_angles_rad[-1], True)
    assert np.all(_rel(sim, ref) < 0.02)
    # the VIP isolates: far less jitter than the rigid mounting on every large axis
    vip = runs["vip"].jitter(2.0).amplitude_rad_s
    assert vip.max() < 0.1 * res.jitter(2.0).amplitude_rad_s.max()


def test_rigid_mount_without_arrays_is_one_rigid_body():
    # analytic limit: payload and bus one free rigid body, w' = I_c^-1 ((r_u - r_c) x F + T)
    d = paper_design().without_array_flexibility()
    r_u = d.bus.base_platform_offset_m + [0, 0, d.struts.joint_plane_separation_m]
    mp, mb = d.payload.mass_kg, d.bus.mass_kg
    r_c = mp * r_u / (mp + mb)

    def shift(inertia, m, v):
        return inertia + m * (v @ v * np.eye(3) - np.outer(v, v))

    I_c = shift(d.payload.inertia_kg_m2, mp, r_u - r_c) + shift(d.bus.inertia_kg_m2, mb, -r_c)
    D = imbalance_phasors(d.cmg, np.zeros(4))[0]
    w = d.cmg.rotor_speed_rad_s
    expected = np.linalg.solve(I_c, np.cross(r_u - r_c, D[:3]) + D[3:]) / (1j * w)
    _, open_ = harmonic_rate_response(d, "rigid", np.zeros(4), controller=False)
    assert_allclose(open_[0], expected, rtol=1e-9)
    res = simulate(d, 2.0, mounting="rigid", initial_attitude_deg=(0, 0, 0))
    assert np.all(_rel(res.jitter(1.5).phasors_rad_s[0], expected) < 0.02)


def test_each_harmonic_is_resolved():
    d = paper_design()
    d = d.replace(cmg=dataclasses.replace(d.cmg, harmonic_numbers=np.array([1.0, 2.37]),
                                          harmonic_amplitude_ratios=np.array([1.0, 0.5])))
    res = simulate(d, 2.5, mounting="vip", initial_attitude_deg=(0, 0, 0))
    sim = res.jitter(2.0).phasors_rad_s
    ref = _independent_rate_phasors(d, *_vip_matrices(d), res.gimbal_angles_rad[-1], True)
    assert sim.shape == (2, 3)
    big = np.abs(ref) > 0.05 * np.abs(ref).max()
    assert np.all(_rel(sim, ref)[big] < 0.02)


def test_slew_from_1p5_deg_settles_and_then_matches_the_frequency_domain():
    d = paper_design()
    res = simulate(d, 20.0, mounting="vip")
    assert res.success, res.message
    assert_allclose(res.attitude_deg[0], 1.5)
    assert np.abs(res.attitude_deg[-1]).max() < 0.015
    assert res.rate_limited_steps > 0 and np.abs(res.gimbal_rates_rad_s).max() <= 3.0 + 1e-12
    sim = res.jitter(5.0).phasors_rad_s
    ref = _independent_rate_phasors(d, *_vip_matrices(d), res.gimbal_angles_rad[-1], True)
    big = np.abs(ref) > 0.05 * np.abs(ref).max()
    assert np.all(_rel(sim, ref)[big] < 0.02)


def test_angular_momentum_is_exchanged_exactly():
    # without imbalance, the structure's angular momentum (rigid rotation modes, Phi^T M x') plus
    # the CMG momentum stays at its initial value, zero: the CMG torque is internal
    d = paper_design()
    d = d.replace(cmg=dataclasses.replace(d.cmg, rotor_mass_centre_offset_m=np.zeros((4, 3)),
                                          principal_axis_misalignment_rad=np.zeros((4, 3))))
    model = build_model(d)
    res = simulate(d, 3.0, mounting="vip", model=model)
    n = model.dof
    L = res.state[:, n:] @ (model.M @ model.rigid_modes[:, 3:6])
    H = res.cluster_momentum_n_m_s
    assert np.abs(H).max() > 5.0
    assert_allclose(L + H, 0.0, atol=1e-9 * np.abs(H).max())
    assert res.neglected_torque_ratio < 0.01


def test_quaternion_round_trip_and_small_angle_error():
    q = quaternion_from_euler_deg([1.5, -20.0, 170.0])
    assert_allclose(np.linalg.norm(q), 1.0)
    assert_allclose(euler_deg_from_quaternion(q), [1.5, -20.0, 170.0], atol=1e-12)
    q = quaternion_from_euler_deg([1e-3, 2e-3, 3e-3])
    assert_allclose(2 * q[1:], np.radians([1e-3, 2e-3, 3e-3]), rtol=1e-4)


@pytest.mark.parametrize("kwargs,fragments", [
    ({"step_s": 2e-3}, ("[simulate] step_s", "at most 0.00125 s", "8 samples per period", "100 Hz", "found 0.002")),
    ({"duration_s": -1.0}, ("[simulate] duration_s", "positive", "found -1.0")),
    ({"control_step_s": 7.7e-4}, ("[simulate] control_step_s", "integer multiple of step_s")),
    ({"mounting": "floating"}, ("[simulate] mounting", "vip, rigid", "floating")),
    ({"control_step_s": 0.5}, ("[simulate] control_step_s", "sampled attitude loop is stable", "spectral radius")),
])
def test_bad_simulation_inputs_are_refused(kwargs, fragments):
    args = {"duration_s": 1.0, **kwargs}
    with pytest.raises(DesignError) as info:
        simulate(paper_design(), source="s.toml", **args)
    msg = str(info.value)
    assert msg.startswith("s.toml: ") and "\n" not in msg
    for f in fragments:
        assert f in msg, msg


def _study(tmp_path, body, design_extra=""):
    (tmp_path / "design.toml").write_text((ROOT / "studies" / "paper_design.toml").read_text() + design_extra)
    p = tmp_path / "sim.toml"
    p.write_text('[study]\nkind = "simulate"\ndesign = "design.toml"\n\n[simulate]\n' + body)
    return p


def test_simulate_study_writes_histories_jitter_and_plots(tmp_path):
    from vipopt.cli import main

    p = _study(tmp_path, "duration_s = 2.0\njitter_window_s = 1.0\nphase_samples = 3\nhistory_step_s = 0.1\n")
    assert main(["run", str(p), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    out = tmp_path / "r" / "sim"
    for name in ("fig7_rate_without_vip.png", "fig8_rate_with_vip.png", "attitude_angles.png", "summary.md",
                 "histories_vip.csv", "steady_state_rigid.csv", "scaling.csv", "comparison_with_paper.csv"):
        assert (out / name).exists(), name
    jit = pd.read_csv(out / "jitter.csv")
    assert set(jit.mounting) == {"vip", "rigid"} and len(jit) == 6
    cmp_ = pd.read_csv(out / "comparison_with_paper.csv")
    assert cmp_.paper.tolist() == [6.2e-6, 3.8e-7, 0.061]
    hist = pd.read_csv(out / "histories_vip.csv")
    assert len(hist) == 20 and hist.time_s.iloc[-1] == pytest.approx(1.9)  # blocks [t, t + 0.1 s)
    assert not hist.isna().to_numpy().any()
    # block mean, min and max of the rate: never point samples of the jitter
    assert (hist.rate_x_min_rad_s <= hist.rate_x_mean_rad_s).iloc[:-1].all()


@pytest.mark.parametrize("body,extra,fragments", [
    ("step_s = 0.002\n", "", ("[simulate] step_s", "at most 0.00125 s", "found 0.002")),
    ("duration_s = -5.0\n", "", ("[simulate] duration_s", "positive", "-5.0")),
    ("", "", None),  # placeholder replaced below
])
def test_bad_study_exits_2_and_writes_nothing(tmp_path, capsys, body, extra, fragments):
    from vipopt.cli import main

    if fragments is None:
        # unknown steering option in the design's [cmg] section
        text = (ROOT / "studies" / "paper_design.toml").read_text().replace(
            'steering_law = "singularity_robust"', 'steering_law = "dither"')
        (tmp_path / "design.toml").write_text(text)
        p = tmp_path / "sim.toml"
        p.write_text('[study]\nkind = "simulate"\ndesign = "design.toml"\n')
        fragments = ("[cmg] steering_law", "singularity_robust", "dither")
    else:
        p = _study(tmp_path, body, extra)
    assert main(["run", str(p), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    for f in fragments:
        assert f in err, err
    assert not (tmp_path / "r" / "sim").exists()


def test_exact_discretisation_equals_an_adaptive_solve_of_the_same_inputs():
    """The structure stepped by DOP853 (rtol 1e-11) with the run's own control torques and its
    mid-step disturbance phasors reproduces the simulated state: the discretisation has no step
    error for the input it models."""
    from scipy.integrate import solve_ivp

    from vipopt.cmg import PhasorPattern
    from vipopt.design import paper_design
    from vipopt.simulation import linear_plant, simulate
    from vipopt.structure import first_order

    d = paper_design()
    res = simulate(d, 0.2, mounting="vip")
    p = linear_plant(d, "vip")
    A, B = first_order(p.M, p.C, p.K, p.U)
    pattern = PhasorPattern(d.cmg)
    w = d.cmg.rotor_speed_rad_s * np.asarray(d.cmg.harmonic_numbers)
    T, x = res.control_step_s, res.state[0].copy()
    for k in range(len(res.cmg_torque_n_m)):
        tau = np.zeros(6)
        tau[3:6] = res.cmg_torque_n_m[k]
        D = pattern.phasors(0.5 * (res.gimbal_angles_rad[k] + res.gimbal_angles_rad[k + 1]))
        sol = solve_ivp(lambda t, x: A @ x + B @ (tau + (np.exp(1j * w * t) @ D).real), (k * T, (k + 1) * T), x,
                        method="DOP853", rtol=1e-11, atol=1e-16)
        x = sol.y[:, -1]
        assert np.abs(x - res.state[k + 1]).max() <= 1e-9 * np.abs(res.state[k + 1]).max()


def test_a_run_that_starts_on_target_settles_and_a_static_only_imbalance_runs(tmp_path):
    import dataclasses

    from vipopt.cli import main
    from vipopt.design import paper_design
    from vipopt.design_io import design_to_toml
    from vipopt.simulation import simulate

    d = paper_design()
    assert simulate(d, 0.5, mounting="vip", initial_attitude_deg=(0.0, 0.0, 0.0)).success
    static = d.replace(cmg=dataclasses.replace(d.cmg, principal_axis_misalignment_rad=np.zeros((4, 3))))
    (tmp_path / "design.toml").write_text(design_to_toml(static))
    (tmp_path / "s.toml").write_text('[study]\nkind = "simulate"\ndesign = "design.toml"\n\n[simulate]\n'
                                     "duration_s = 1.0\njitter_window_s = 0.5\nphase_samples = 5\n"
                                     "history_step_s = 0.1\nfine_window_s = 0.1\n")
    assert main(["run", str(tmp_path / "s.toml"), "--results-dir", str(tmp_path / "r"), "--quiet"]) == 0
    scaling = pd.read_csv(tmp_path / "r" / "s" / "scaling.csv")
    assert scaling.status.str.contains("no ratio").any()  # the static x0 case has no disturbance
