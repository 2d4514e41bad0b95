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
    assert "gain_margin_db_z" in frame and "bandwidth_hz_x" in frame and "feasible" in frame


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
