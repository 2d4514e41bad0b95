import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.batch import BatchInputs, evaluate_batch
from vipopt.design import paper_design
from vipopt.requirements import evaluate


@pytest.fixture(scope="module")
def batch():
    base = paper_design()
    rng = np.random.default_rng(42)
    N = 24
    inputs = BatchInputs(rng.uniform(5e4, 4e5, (N, 6)), rng.uniform(200, 3000, (N, 6)), rng.uniform(0.05, 3.0, N),
                         10 ** rng.uniform(-4.5, -1.3, N), paper_design().bus.inertia_kg_m2 * rng.uniform(0.8, 1.2, (N, 1, 1)))
    return base, inputs, evaluate_batch(base, inputs, chunk=10)


def test_batch_equals_the_single_design_path(batch):
    # the batched modal path against the exact single-design path (Hamiltonian level sets,
    # eigenvalue crossing candidates), design by design, on designs with damping down to 3e-5
    base, inputs, br = batch
    for i in range(len(inputs)):
        ev = evaluate(inputs.design(base, i))
        assert_allclose(br.isolation_peak[i], [ev.isolation_peaks[k].transmissibility
                                               for k in ("x", "y", "z", "rx", "ry", "rz")], rtol=1e-9)
        assert_allclose(br.torque_deviation[i], [ev.torque_deviations[k].deviation for k in ("rx", "ry", "rz")],
                        rtol=1e-7)
        for j, a in enumerate("xyz"):
            m = ev.margins[a]
            if math.isinf(m.gain_margin_db):
                assert math.isinf(br.gain_margin_db[i, j])
            else:
                assert_allclose(br.gain_margin_db[i, j], m.gain_margin_db, atol=1e-7)
            assert_allclose(br.phase_margin_deg[i, j], m.phase_margin_deg, atol=1e-6)
            assert_allclose(br.bandwidth_hz[i, j], m.bandwidth_hz, rtol=1e-9)
        assert (br.spectral_abscissa[i] < 0) == ev.closed_loop_stable
        assert br.feasible[i] == ev.feasible
        for r in ev.requirements:
            assert br.passed[r.name][i] == r.passed, r.name


def test_batch_frame_has_unit_suffixed_columns(batch):
    _, inputs, br = batch
    frame = br.frame()
    assert len(frame) == len(inputs)
    assert "gain_margin_z_db" in frame and "bandwidth_x_hz" in frame and "feasible" in frame
    assert "isolation_rz" in frame and "slack_gain_margin_z_db" in frame and "pass_torque_deviation_rz" in frame


def test_results_do_not_depend_on_the_other_designs_in_a_chunk():
    # each design's grid is its own; a design evaluated alone and among 63 others must agree
    # (this once failed: repeated padding points took the place of a real local maximum)
    base = paper_design()
    rng = np.random.default_rng(3)
    M, N = 1024, 64  # draw as the validation run that found the bug did, keep the first 64
    draws = (rng.uniform(5e4, 4e5, (M, 6)), rng.uniform(200, 3000, (M, 6)), rng.uniform(0.05, 3.0, M),
             10 ** rng.uniform(-4.5, -1.3, M))
    inputs = BatchInputs(*(x[:N] for x in draws))
    together = evaluate_batch(base, inputs, chunk=N)
    for i in (0, 17, 40):
        alone = evaluate_batch(base, BatchInputs(inputs.stiffness_n_per_m[i:i + 1], inputs.damping_n_s_per_m[i:i + 1],
                                                 inputs.array_fundamental_hz[i:i + 1],
                                                 inputs.array_damping_ratio[i:i + 1]))
        assert_allclose(together.torque_deviation[i], alone.torque_deviation[0], rtol=1e-9)
        assert_allclose(together.isolation_peak[i], alone.isolation_peak[0], rtol=1e-9)
        assert_allclose(together.phase_margin_deg[i], alone.phase_margin_deg[0], atol=1e-7)
        g1, g2 = together.gain_margin_db[i], alone.gain_margin_db[0]
        assert np.array_equal(np.isinf(g1), np.isinf(g2))
        assert_allclose(g1[np.isfinite(g1)], g2[np.isfinite(g2)], atol=1e-7)


def test_unstable_loop_keeps_the_phase_crossover_beside_an_unstable_pole():
    # light strut damping makes the closed loop unstable; the crossing at 27.0 Hz that sets the
    # y-axis margin lies beside an unstable closed-loop pole, whose resonance is as narrow as its
    # real part says (anchoring it by -Re would have put every grid point on the pole itself)
    base = paper_design()
    inputs = BatchInputs(
        np.array([[704226.047163661, 705838.9656144095, 699065.2610548366, 703473.2810101598,
                   714630.8466875346, 625200.0161611813]]),
        np.array([[71.44518443197317, 82.9902085427498, 84.89311492336411, 81.38403578175628,
                   82.70368829828514, 85.53209045694271]]),
        np.array([0.08208431179758706]), np.array([0.04431264325389075]),
        np.array([[[1572.8747729593379, -22.857411100595804, -10.140733938412424],
                   [-22.857411100595804, 1318.4610095653402, -15.075714852316738],
                   [-10.140733938412424, -15.07571485231674, 1119.1871776014518]]]))
    br = evaluate_batch(base, inputs)
    ev = evaluate(inputs.design(base, 0))
    assert not ev.closed_loop_stable and not br.spectral_abscissa[0] < 0
    for j, a in enumerate("xyz"):
        m = ev.margins[a]
        if math.isinf(m.gain_margin_db):
            assert math.isinf(br.gain_margin_db[0, j])
        else:
            assert_allclose(br.gain_margin_db[0, j], m.gain_margin_db, atol=1e-7)
    assert math.isfinite(br.gain_margin_db[0, 1])


def test_bandwidth_is_the_first_fall_even_in_a_narrow_dip():
    # next to a 0.08 % damped array mode |L/(1+L)| dips just below 1/sqrt(2) for a few mHz: that
    # is the first fall (dense sampling of the single-design loop response agrees)
    from vipopt.batch import inputs_from_designs
    from vipopt.margins import AttitudeLoop

    base = paper_design()
    d = base.with_struts(32270.0, 3982.0).with_arrays(fundamental_hz=0.06154, damping_ratio=8.1655e-4)
    br = evaluate_batch(base, inputs_from_designs(base, [d]))
    f = np.linspace(0.05, 0.08, 30001)
    L = AttitudeLoop(d).loop_response(2 * np.pi * f, "y")
    below = np.abs(L / (1 + L)) < 1 / math.sqrt(2)
    first = f[np.argmax(below)]
    assert below.any() and abs(br.bandwidth_hz[0, 1] - first) <= 2e-6
    # the single-design path brackets the dip with the Hamiltonian of T at 1/sqrt(2), and agrees
    single = AttitudeLoop(d).margins("y").bandwidth_hz
    assert_allclose(single, br.bandwidth_hz[0, 1], rtol=1e-9)
