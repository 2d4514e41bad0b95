import dataclasses
import math

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import paper_design
from vipopt.margins import AttitudeLoop, loop_margins

KP, KI, KD, I_ZZ = 2000.0, 0.1, 3200.0, 1255.0


def _ss_loop(A, B, C):
    A, B, C = map(np.atleast_2d, (A, B, C))

    def L(w):
        n = A.shape[0]
        return np.array([(C @ np.linalg.solve(1j * wi * np.eye(n) - A, B))[0, 0] for wi in np.atleast_1d(w)])

    return L, (A, B, C)


def _rigid_pid():
    # states [theta, rate, int theta]; L = (K_p + K_i/s + K_d s) / (I s^2)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    B = np.array([[0.0], [1.0 / I_ZZ], [0.0]])
    C = np.array([[KP, KD, KI]])
    return _ss_loop(A, B, C)


def test_rigid_body_pid_analytic_phase_margin_and_infinite_gain_margin():
    L, real = _rigid_pid()
    m = loop_margins(L, real)
    # |L| = 1: I^2 u^3 - K_d^2 u^2 - (K_p^2 - 2 K_d K_i) u - K_i^2 = 0 with u = w^2
    roots = np.roots([I_ZZ**2, -KD**2, -(KP**2 - 2 * KD * KI), -KI**2])
    u = max(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    w = math.sqrt(u)
    # angle L = angle(K_p + j(K_d w - K_i / w)) - 180 deg, so PM is that first angle
    pm = math.degrees(math.atan2(KD * w - KI / w, KP))
    assert_allclose(m.gain_crossover_hz, w / (2 * math.pi), rtol=1e-12)
    assert_allclose(m.phase_margin_deg, pm, rtol=1e-12)
    assert m.gain_margin_db == math.inf
    # the integral-action crossing at w = sqrt(K_i / K_d) only limits a gain reduction
    assert_allclose(m.phase_crossovers_hz[0], math.sqrt(KI / KD) / (2 * math.pi), rtol=1e-10)
    assert_allclose(m.gain_reduction_margin_db, 20 * math.log10(KP / (I_ZZ * KI / KD)), rtol=1e-10)


def test_known_gain_margin_third_order_lag():
    # L = K / (s + 1)^3: phase -180 deg at w = sqrt(3), |L| = K / 8, so GM = 8 / K
    K = 2.0
    A = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -1.0]])
    L, real = _ss_loop(A, [[0.0], [0.0], [1.0]], [[K, 0.0, 0.0]])
    m = loop_margins(L, real)
    assert_allclose(m.gain_margin_db, 20 * math.log10(8 / K), rtol=1e-12)
    assert_allclose(m.phase_crossover_hz, math.sqrt(3) / (2 * math.pi), rtol=1e-12)
    # python-control agrees on this low-order loop (transfer-function method is fine at n = 3)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(control.tf([K], [1, 3, 3, 1]))
    assert_allclose(m.gain_margin_db, 20 * math.log10(gm), rtol=1e-9)
    assert_allclose(m.phase_margin_deg, pm, rtol=1e-9)
    assert_allclose(2 * math.pi * m.gain_crossover_hz, wgc, rtol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_python_control_on_random_low_order_loops(seed):
    rng = np.random.default_rng(seed)
    poles = np.concatenate([-rng.uniform(0.2, 3.0, 2), [-0.1 + 2j, -0.1 - 2j]])
    den = np.real(np.poly(poles))
    num = [rng.uniform(0.5, 3.0) * np.prod(np.abs(poles))]
    sys = control.ss(control.tf(num, den))
    L, real = _ss_loop(sys.A, sys.B, sys.C)
    m = loop_margins(L, real)
    gms, pms, _, wpcs, wgcs, _ = control.stability_margins(control.tf(num, den), returnall=True)
    ours_pc = np.array(m.phase_crossovers_hz) * 2 * math.pi
    theirs = np.sort(wpcs[np.real([control.tf(num, den)(1j * w) for w in wpcs]) < 0])
    assert_allclose(ours_pc, theirs, rtol=1e-8)
    assert_allclose(np.array(m.gain_crossovers_hz) * 2 * math.pi, np.sort(wgcs), rtol=1e-8)


def test_lightly_damped_mode_between_grid_points_sets_the_margin():
    # rigid-body PID times a pole-zero pair at 20 Hz with zeta = 1e-5 (pole below zero: the
    # phase dips by nearly 180 deg within a band 1e-5 wide and crosses -180 deg twice there)
    wp, wz, zeta = 2 * math.pi * 20.0, 2 * math.pi * 20.02, 1e-5
    Lr, real_r = _rigid_pid()
    # flexible factor in series with the rigid-body loop
    fac = control.ss(control.tf([1, 2 * zeta * wz, wz * wz], [1, 2 * zeta * wp, wp * wp]) * (wp * wp / (wz * wz)))
    rig = control.ss(real_r[0], real_r[1], real_r[2], 0)
    series = control.series(rig, fac)
    L, real = _ss_loop(series.A, series.B, series.C)
    D = np.asarray(series.D).item()
    Lfull = lambda w: L(w) + D
    assert abs(D) < 1e-12
    m = loop_margins(Lfull, real, points=500)
    assert math.isfinite(m.gain_margin_db)
    f_pc = m.phase_crossover_hz
    assert 19.99 < f_pc < 20.03
    # a brute-force grid 1e-8 wide in relative terms finds the same phase-crossover gain
    w = 2 * math.pi * np.linspace(19.999, 20.021, 400001)
    # evaluated analytically, for speed
    s = 1j * w
    Lw = (KP + KI / s + KD * s) / (I_ZZ * s * s) * (s * s + 2 * zeta * wz * s + wz * wz) / (
        s * s + 2 * zeta * wp * s + wp * wp) * (wp * wp / (wz * wz))
    crossings = np.nonzero(np.diff(np.sign(Lw.imag)) != 0)[0]
    crossings = [k for k in crossings if Lw[k].real < 0]
    brute_gm = -20 * math.log10(max(abs(Lw[k]) for k in crossings if abs(Lw[k]) < 1))
    assert_allclose(m.gain_margin_db, brute_gm, atol=1e-3)
    # a 2000-point logarithmic grid from python-control's FRD method misses it entirely
    wg = np.geomspace(1e-3, 1e3, 2000)
    sg = 1j * wg
    Lg = (KP + KI / sg + KD * sg) / (I_ZZ * sg * sg) * (sg * sg + 2 * zeta * wz * sg + wz * wz) / (
        sg * sg + 2 * zeta * wp * sg + wp * wp) * (wp * wp / (wz * wz))
    gm_grid = control.stability_margins((np.abs(Lg), np.degrees(np.unwrap(np.angle(Lg))), wg))[0]
    assert not math.isclose(20 * math.log10(gm_grid), m.gain_margin_db, abs_tol=1.0)


@pytest.mark.parametrize("loop_model", ["coupled", "cascade"])
def test_realisation_equals_frequency_response(loop_model):
    loop = AttitudeLoop(paper_design(), loop_model=loop_model)
    w = np.array([0.01, 0.4, 2.5, 7.7, 46.0, 300.0])
    for axis in "xyz":
        A, B, C = loop.loop_realisation(axis)
        Lr = np.array([(C @ np.linalg.solve(1j * wi * np.eye(len(A)) - A, B))[0, 0] for wi in w])
        assert_allclose(Lr, loop.loop_response(w, axis), rtol=1e-9)


@pytest.mark.parametrize("loop_model", ["coupled", "cascade"])
def test_margins_do_not_depend_on_the_grid(loop_model):
    loop = AttitudeLoop(paper_design(), loop_model=loop_model)
    for axis in "xyz":
        coarse, fine = loop.margins(axis, points=200), loop.margins(axis, points=6000)
        for field in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz", "bandwidth_hz"):
            assert_allclose(getattr(coarse, field), getattr(fine, field), rtol=1e-10)


def _scaled(design, axis, factor):
    c = design.controller
    i = "xyz".index(axis)
    scale = np.ones(3)
    scale[i] = factor
    return design.replace(controller=dataclasses.replace(
        c, proportional_gain_n_m_per_rad=c.proportional_gain_n_m_per_rad * scale,
        integral_gain_n_m_per_rad_s=c.integral_gain_n_m_per_rad_s * scale,
        derivative_gain_n_m_s_per_rad=c.derivative_gain_n_m_s_per_rad * scale))


@pytest.mark.parametrize("loop_model,axis", [("coupled", "x"), ("coupled", "z"), ("cascade", "y")])
def test_gain_margin_is_where_the_closed_loop_goes_unstable(loop_model, axis):
    # Independent check of the margin against closed-loop eigenvalues: raising axis i's PID
    # gains by the gain margin puts a closed-loop pole on the imaginary axis at the phase
    # crossover frequency.
    d = paper_design()
    m = AttitudeLoop(d, loop_model=loop_model).margins(axis)
    g = 10 ** (m.gain_margin_db / 20)
    below = AttitudeLoop(_scaled(d, axis, g * (1 - 1e-4)), loop_model=loop_model)
    above = AttitudeLoop(_scaled(d, axis, g * (1 + 1e-4)), loop_model=loop_model)
    assert below.is_stable() and not above.is_stable()
    lam = above.closed_loop_eigenvalues()
    lam = lam[lam.real > 0]
    assert_allclose(np.abs(lam.imag).min() / (2 * np.pi), m.phase_crossover_hz, rtol=1e-3)


def test_paper_threshold_in_the_cascade_and_not_in_the_coupled_loop():
    # Fig. 6 / Sect. 3.2: unstable below 0.1 % array damping, satisfactory above 0.15 %
    low, high = paper_design().with_arrays(damping_ratio=0.0005), paper_design().with_arrays(damping_ratio=0.002)
    assert not AttitudeLoop(low, loop_model="cascade").is_stable()
    assert AttitudeLoop(high, loop_model="cascade").is_stable()
    assert AttitudeLoop(low, loop_model="coupled").is_stable()


def test_unstable_closed_loop_is_reported_not_raised():
    from vipopt.requirements import evaluate

    ev = evaluate(paper_design().with_arrays(damping_ratio=0.0005), loop_model="cascade")
    assert ev.closed_loop_stable is False
    row = [r for r in ev.requirements if r.name == "closed_loop_spectral_abscissa"][0]
    assert row.value > 0 and not row.passed and not ev.feasible


def test_pid_gains_are_the_papers():
    # Sect. 3.2 of the seed paper: K_p = 2000, K_i = 0.1, K_d = 3200 on every axis
    from vipopt.margins import pid_gains

    kp, ki, kd = pid_gains(paper_design().controller)
    for got, want in ((kp, 2000.0), (ki, 0.1), (kd, 3200.0)):
        assert got.dtype == float and got.shape == (3,)
        assert_allclose(got, want, rtol=0)


# ----------------------------------------------------------------------------------------------
# vipopt.stability_margins: the public routine
# ----------------------------------------------------------------------------------------------

def test_phase_crossover_at_zero_frequency():
    # L = -0.5 / (s + 1): L(0) = -0.5 is on the negative real axis, GM = 20 log10(2) at 0 Hz
    import vipopt

    m = vipopt.stability_margins((np.array([[-1.0]]), np.array([[1.0]]), np.array([[-0.5]]), np.array([[0.0]])))
    assert_allclose(m.gain_margin_db, 20 * np.log10(2.0), rtol=1e-12)
    assert m.phase_crossover_hz == 0.0
    # with a feedthrough: L = 0.5 (s - 1) / (s + 1) = 0.5 - 1 / (s + 1), |L| = 0.5 everywhere
    m = vipopt.stability_margins((np.array([[-1.0]]), np.array([[1.0]]), np.array([[-1.0]]), np.array([[0.5]])))
    assert_allclose(m.gain_margin_db, 20 * np.log10(2.0), rtol=1e-12) and m.phase_crossover_hz == 0.0
    assert math.isinf(m.phase_margin_deg)


def test_textbook_margins_and_python_control_where_it_is_right():
    import control

    import vipopt

    # 4 / ((s+1)(s+2)(s+3)): phase crossover at w = sqrt(11) (Routh), |G| there 1/60, GM = 15
    G = control.tf([4.0], [1.0, 6.0, 11.0, 6.0])
    m = vipopt.stability_margins(G)
    assert_allclose(m.gain_margin_db, 20 * np.log10(15.0), rtol=1e-12)
    assert_allclose(2 * np.pi * m.phase_crossover_hz, np.sqrt(11.0), rtol=1e-12)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(G)
    assert_allclose(20 * np.log10(gm), m.gain_margin_db, rtol=1e-9)
    assert_allclose(wpc, 2 * np.pi * m.phase_crossover_hz, rtol=1e-9)
    # 0.5 + 3 / (s + 1), a feedthrough: |L| = 1 at w = sqrt(15), PM = 180 - atan(3 sqrt(15) / 11)
    G = control.tf([0.5, 3.5], [1.0, 1.0])
    m = vipopt.stability_margins(G)
    assert_allclose(2 * np.pi * m.gain_crossover_hz, np.sqrt(15.0), rtol=1e-12)
    assert_allclose(m.phase_margin_deg, 180.0 - np.degrees(np.arctan2(3 * np.sqrt(15.0), 11.0)), rtol=1e-12)
    assert math.isinf(m.gain_margin_db)
    gm, pm, _, _, wgc, _ = control.stability_margins(G)
    assert_allclose(pm, m.phase_margin_deg, rtol=1e-9) and math.isinf(gm)
    # a state-space system gives the same answer as its tuple
    ss = control.ss(control.tf([4.0], [1.0, 6.0, 11.0, 6.0]))
    m2 = vipopt.stability_margins((ss.A, ss.B, ss.C, ss.D))
    assert_allclose(m2.gain_margin_db, 20 * np.log10(15.0), rtol=1e-12)


def test_stability_margins_refuses_what_it_cannot_read():
    import control

    import vipopt

    with pytest.raises(ValueError, match="SISO"):
        vipopt.stability_margins((np.eye(2), np.ones((2, 2)), np.ones((1, 2)), np.zeros((1, 2))))
    with pytest.raises(TypeError, match="python-control system"):
        vipopt.stability_margins("L(s)")
    with pytest.raises(ValueError, match="continuous-time"):
        vipopt.stability_margins(control.tf([1.0], [1.0, 0.5], 0.1))


def _with_modes(design, modes, ratio=1.12):
    """``design`` with ``modes`` modes on every array, the paper's frequencies extended geometrically."""
    import dataclasses

    arrays = []
    for a in design.arrays:
        f = list(np.asarray(a.frequencies_hz, float))
        while len(f) < modes:
            f.append(f[-1] * ratio)
        arrays.append(dataclasses.replace(a, frequencies_hz=np.array(f[:modes]),
                                          damping_ratio=np.full(modes, float(a.damping_ratio[0])), mode_kinds=None))
    return design.replace(arrays=tuple(arrays))


@pytest.mark.parametrize("loop_model", ["coupled", "cascade"])
def test_large_models_use_the_verified_modal_plant_and_keep_their_margins(loop_model, monkeypatch):
    """From statespace.MODAL_MIN_STATES flexible states the continuous plant is evaluated in modal form
    once it agrees with the dense solve: on a 120-state model it equals the dense plant to 1e-10.
    With the threshold lowered to the paper's 30 states (so that the dense margins stay cheap), the
    margins equal the dense path's to 1e-12 and a failed check falls back to it bit for bit; at the
    default threshold the paper's model keeps the dense solve."""
    import dataclasses

    import vipopt.statespace as statespace
    from vipopt.design import paper_design

    base = paper_design()
    base = base.replace(controller=dataclasses.replace(base.controller, loop_model=loop_model))
    big = _with_modes(base, 18)                        # 120 flexible states
    loop = AttitudeLoop(big)
    assert loop._flexible_realisation[0].shape[0] >= statespace.MODAL_MIN_STATES
    w = 2 * np.pi * np.geomspace(0.01, 300.0, 200)
    loop.plant_response(w)
    assert loop._modal_plant
    dense = loop._dense_flexible_plant(w)
    assert np.abs(loop._modal_plant(w) - dense).max() <= 1e-10 * np.abs(dense).max()
    small = AttitudeLoop(base)
    slow = small.all_margins()
    assert small._modal_plant is False
    monkeypatch.setattr(statespace, "MODAL_MIN_STATES", 30)
    modal = AttitudeLoop(base)
    fast = modal.all_margins()
    assert modal._modal_plant
    for axis in "xyz":
        for field in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz", "bandwidth_hz"):
            a, b = getattr(fast[axis], field), getattr(slow[axis], field)
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12), (axis, field)
    monkeypatch.setattr(statespace, "MODAL_RTOL", 0.0)  # no modal form passes: the dense solve, exactly
    refused = AttitudeLoop(base)
    assert refused.all_margins() == slow and refused._modal_plant is False


def test_large_sampled_loops_use_the_verified_modal_zoh_and_keep_their_margins(monkeypatch):
    """A sampled coupled loop on a large model takes the flexible part's ZOH in modal form,
    sum_k (C v_k) psi_k (u_k^T B) / ((z - 1) - expm1(lambda_k T)), once it agrees with the dense
    solve: it equals C (zI - Phi_f)^-1 Gamma_f of the matrix ZOH, and the margins equal the dense
    path's. The block-by-block dense solve equals the whole grid at once bit for bit. (The modal
    threshold is lowered to the paper's 30 states here, so that the dense margins stay cheap.)"""
    import dataclasses

    import vipopt.margins as margins
    import vipopt.statespace as statespace
    from vipopt.design import paper_design

    base = paper_design()
    sampled = base.replace(controller=dataclasses.replace(base.controller, control_period_s=0.01))
    small = AttitudeLoop(sampled)
    small.all_margins()
    assert small._sampled_modal_plant is False          # below MODAL_MIN_STATES: the dense solve
    monkeypatch.setattr(statespace, "MODAL_MIN_STATES", 30)
    loop = AttitudeLoop(sampled)
    fast = loop.all_margins()
    assert loop._sampled_modal_plant
    T = 0.01
    w = 2 * np.pi * np.geomspace(0.01, 49.0, 150)
    zm1 = 2j * np.sin(0.5 * w * T) * np.exp(0.5j * w * T)
    Phi, Gam, C = loop._sampled_flexible
    n = Phi.shape[0]
    whole = C @ np.linalg.solve(zm1[:, None, None] * np.eye(n) - (Phi - np.eye(n)),
                                np.broadcast_to(Gam, (len(w),) + Gam.shape))
    assert np.array_equal(margins._dense_sampled(zm1, Phi, Gam, C), whole)
    assert np.abs(loop._sampled_modal_plant(zm1) - whole).max() <= 1e-10 * np.abs(whole).max()
    slow = small.all_margins()
    for axis in "xyz":
        for field in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz", "bandwidth_hz"):
            a, b = getattr(fast[axis], field), getattr(slow[axis], field)
            assert a == pytest.approx(b, rel=1e-9, abs=1e-12), (axis, field)
    # a failed check falls back to the dense solve, exactly
    monkeypatch.setattr(statespace, "MODAL_RTOL", 0.0)
    refused = AttitudeLoop(sampled)
    assert refused.all_margins() == slow and refused._sampled_modal_plant is False
