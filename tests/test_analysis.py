import numpy as np
from numpy.testing import assert_allclose

from vipopt.analysis import corner_frequencies, isolation_peaks, modal_frequencies, torque_deviations
from vipopt.design import DIRECTIONS, paper_design
from vipopt.statespace import frequency_response
from vipopt.structure import build_model


def test_corner_frequency_range_matches_paper(design):
    # Sect. 3.2: corner frequencies 6.83-11.5 Hz, theta_z the highest at 11.5 Hz.
    # Tolerance 5 %: the paper does not define "corner frequency"; with the struts' damping
    # ratios of 0.12-0.21 the resonance peak and the undamped natural frequency differ by up
    # to sqrt(1 - 2 zeta^2) ~ 4.5 %, so definitions alone span about that much. A wrong model
    # (a sign in the strut Jacobian, a lever arm) moves these by tens of per cent.
    c = corner_frequencies(design)
    freqs = {d: c[d].freq_hz for d in DIRECTIONS}
    assert_allclose(min(freqs.values()), 6.83, rtol=0.05)
    assert_allclose(max(freqs.values()), 11.5, rtol=0.05)
    assert max(freqs, key=freqs.get) == "rz"


def test_isolation_peaks_are_at_least_a_dense_grid(model):
    f = np.geomspace(100, 1e5, 20001)
    G = np.abs(np.diagonal(frequency_response(model, f), axis1=1, axis2=2))
    peaks = isolation_peaks(model, 100.0)
    for i, d in enumerate(DIRECTIONS):
        assert peaks[d].transmissibility >= G[:, i].max() * (1 - 1e-12)
        assert peaks[d].transmissibility <= peaks[d].bound


def test_theta_z_isolation_peak_matches_independent_implementation(model):
    # docs/model.md, "Independently checked numbers": an independent implementation found a dense-grid theta_z peak of 0.054
    # above 100 Hz for the paper's design (two printed digits)
    assert_allclose(isolation_peaks(model, 100.0)["rz"].transmissibility, 0.054, atol=0.0005)


def test_torque_deviation_against_dense_grid(model):
    f = np.concatenate([np.geomspace(1e-4, 2.0, 200001), [2.0]])
    G = np.abs(np.diagonal(frequency_response(model, f), axis1=1, axis2=2))
    dev = torque_deviations(model, 2.0)
    for name in ("rx", "ry", "rz"):
        i = DIRECTIONS.index(name)
        grid_dev = np.abs(G[:, i] - 1).max()
        assert dev[name].deviation >= grid_dev * (1 - 1e-9)
        assert dev[name].deviation <= grid_dev * (1 + 1e-3)


def test_lightly_damped_array_mode_sets_the_torque_deviation():
    # zeta = 1e-5: the resonance is 1e-5 wide relative; a 2000-point grid misses it
    d = paper_design().with_arrays(fundamental_hz=1.0, damping_ratio=1e-5)
    m = build_model(d)
    grid = np.geomspace(1e-3, 2.0, 2000)
    G = np.abs(frequency_response(m, grid)[:, 5, 5])
    dev = torque_deviations(m, 2.0)["rz"]
    assert dev.deviation > 2 * np.abs(G - 1).max()
    # and it is the true peak: a very fine local grid around it finds no more
    local = dev.freq_hz * (1 + np.linspace(-2e-4, 2e-4, 40001))
    G_local = np.abs(frequency_response(m, local)[:, 5, 5])
    assert dev.deviation >= np.abs(G_local - 1).max() * (1 - 1e-9)
    # the deviation at the attained frequency is real: re-evaluate there
    g_at = np.abs(frequency_response(m, [dev.freq_hz])[0, 5, 5])
    assert_allclose(abs(g_at - 1), dev.deviation, rtol=1e-9)


def test_modal_frequencies_include_array_and_suspension_modes(model):
    f, z = modal_frequencies(model)
    assert len(f) == model.dof - 6
    assert np.all(np.diff(f) >= 0)
    # arrays at 1.02 Hz cantilevered couple up to at least that frequency; struts above 5 Hz
    assert f.min() >= 1.02 * 0.999 and f.max() > 10
    assert np.all((z > 0) & (z < 1))
