import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.certify import certify_band, certify_design
from vipopt.design import paper_design
from resonant_systems import ORDERS, gain, make_system, resonant_systems

ROOT = Path(__file__).resolve().parents[1]


def test_certificate_is_tight_and_never_below_the_exact_peak():
    for c in certify_design(paper_design()):
        assert c.certified_bound >= c.exact_peak * (1 - 1e-9), c
        assert c.certified_bound <= c.exact_peak * (1 + 1e-4), c
        assert c.proves_requirement and c.solve_time_s < 60


def test_single_mode_above_the_band_edge_is_analytic():
    # G = w^2 / (s^2 + 2 z w s + w^2) with w = 3 w_h: the band contains the resonance, whose
    # peak is 1 / (2 z sqrt(1 - z^2))
    wh, z = 2 * math.pi * 100.0, 0.05
    w = 3 * wh
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[w * w, 0.0]])
    gamma, status = certify_band(A, B, C, wh, scale=10.0)
    assert_allclose(gamma, 1 / (2 * z * math.sqrt(1 - z * z)), rtol=1e-4)
    # and a mode below the band edge is certified at its value at the edge
    w = 0.5 * wh
    A = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    C = np.array([[w * w, 0.0]])
    gamma, status = certify_band(A, B, C, wh, scale=0.3)
    edge = abs(w * w / ((1j * wh) ** 2 + 2j * z * w * wh + w * w))
    assert_allclose(gamma, edge, rtol=1e-4)
    assert gamma >= edge * (1 - 1e-9)


def test_stiff_struts_are_not_certified(tmp_path):
    text = (ROOT / "studies" / "paper_design.toml").read_text()
    text = text.replace("stiffness_n_per_m = [150000.0, 150000.0, 150000.0, 150000.0, 150000.0, 150000.0]",
                        "stiffness_n_per_m = 3000000.0")
    p = tmp_path / "stiff.toml"
    p.write_text(text)
    out = subprocess.run([sys.executable, "-m", "vipopt", "certify", str(p), "--direction", "rz"],
                         capture_output=True, text=True)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "NOT proved" in out.stdout


# ---- lightly damped systems (issue 12, item 3) ---------------------------------------------------
# System 0 is of order 3 with damping 1e-5 at a mode inside the band; 1 is of order 2; 5, 10 and 15
# (orders 5, 10, 15) also have damping 1e-5 inside the band. Before the modal form the first
# returned a bound 4.6 % above the peak and the other four Clarabel errors.
HARD = (0, 1, 5, 10, 15)


def _high_precision_check(cert, digits=50):
    """Re-check a BandCertificate in 50-digit arithmetic: Q > 0 and minus the LMI > 0 (Cholesky)."""
    import mpmath

    with mpmath.workdps(digits):
        A, B, C, P, Q = (mpmath.matrix(M.tolist()) for M in (cert.A, cert.B, cert.C, cert.P, cert.Q))
        n = cert.A.shape[0]
        X = mpmath.matrix(n, n + 1)
        Y = mpmath.matrix(n, n + 1)
        for i in range(n):
            for j in range(n):
                X[i, j] = A[i, j]
            X[i, n] = B[i, 0]
            Y[i, i] = 1
        F = X.T * Q * X + X.T * P * Y + Y.T * P * X - mpmath.mpf(cert.band_edge_sq) * (Y.T * Q * Y)
        CC = C.T * C
        for i in range(n):
            for j in range(n):
                F[i, j] += CC[i, j]
        F[n, n] -= mpmath.mpf(cert.gamma_sq)
        mpmath.cholesky(Q)  # raises ValueError unless positive definite
        mpmath.cholesky(-F)


def test_generated_systems_and_their_exact_peaks():
    s = make_system(0)
    assert s.order == 3 and s.min_damping == 1e-5
    for k in HARD:
        s = make_system(k)
        assert np.all(np.linalg.eigvals(s.A).real < 0)
        # the level-set peak is attained (the grid never exceeds it) and the dense grid finds it
        assert s.exact_peak * (1 - 1e-4) <= s.grid_peak <= s.exact_peak * (1 + 1e-9), s
    assert len(ORDERS) == 25 and sorted(set(ORDERS)) == list(range(2, 25))


@pytest.mark.parametrize("k", HARD)
def test_lightly_damped_system_is_certified_within_one_percent(k):
    s = make_system(k)
    gamma, status = certify_band(s.A, s.B, s.C, s.omega_h_rad_s, scale=s.exact_peak)
    assert s.exact_peak * (1 - 1e-9) <= gamma <= s.exact_peak * 1.01, (gamma / s.exact_peak, status)
    assert status.startswith("verified in float64") and "\n" not in status


@pytest.mark.parametrize("k", (0, 10))
def test_certificate_holds_in_50_digit_arithmetic(k):
    s = make_system(k)
    gamma, status, cert = certify_band(s.A, s.B, s.C, s.omega_h_rad_s, scale=s.exact_peak,
                                       return_certificate=True)
    assert gamma == cert.bound and gamma >= s.exact_peak
    _high_precision_check(cert)
    # the checked realisation's transfer function is the original's (to rounding)
    w = np.array([s.omega_h_rad_s, *np.abs(np.linalg.eigvals(s.A).imag)])
    w = w[w >= s.omega_h_rad_s]
    g_cert = gain(cert.A, cert.B, cert.C, w / cert.freq_scale) * cert.output_scale
    assert_allclose(g_cert, gain(s.A, s.B, s.C, w), rtol=1e-8)


def test_a_certificate_that_does_not_check_is_refused():
    s = make_system(0)
    _, _, cert = certify_band(s.A, s.B, s.C, s.omega_h_rad_s, scale=s.exact_peak, return_certificate=True)
    real = {"A": cert.A, "B": cert.B, "C": cert.C, "w2": cert.band_edge_sq}
    from vipopt.certify import _certified_level

    g2, *_ = _certified_level(real, cert.P, cert.Q)
    assert g2 <= cert.gamma_sq
    # a broken P or Q is refused, with the reason
    g2, _, _, why = _certified_level(real, cert.P, -cert.Q)
    assert not math.isfinite(g2) and why == "not verified in float64: Q not positive definite"
    g2, _, _, why = _certified_level(real, -cert.P, cert.Q)
    assert not math.isfinite(g2) and why == "not verified in float64: leading block not negative definite"


def test_failures_say_why_in_one_line():
    s = make_system(1)
    gamma, status = certify_band(s.A, s.B, s.C, s.omega_h_rad_s, scale=s.exact_peak, solver="NO_SUCH_SOLVER")
    assert gamma == math.inf and "\n" not in status
    assert status.startswith("no certificate") and "solver error" in status and "NO_SUCH_SOLVER" in status
    # an undamped mode inside the band: no finite bound exists
    w = 2 * s.omega_h_rad_s
    A = np.array([[0.0, w], [-w, 0.0]])
    gamma, status = certify_band(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), s.omega_h_rad_s)
    assert gamma == math.inf and status == "no certificate: an undamped pole in the band makes |G| unbounded"


@pytest.mark.slow
def test_goal_24_of_25_lightly_damped_systems_within_one_percent_in_30_s_each():
    # the wall times and the table are in results/benchmarks/certify_resonant.md
    # (benchmarks/bench_certify.py); this is the goal's assertion, outside the default suite
    within, slow = [], []
    for s in resonant_systems():
        t0 = time.perf_counter()
        gamma, status = certify_band(s.A, s.B, s.C, s.omega_h_rad_s, scale=s.exact_peak)
        elapsed = time.perf_counter() - t0
        assert gamma >= s.exact_peak * (1 - 1e-9), (s.index, status)
        within.append(gamma <= 1.01 * s.exact_peak)
        if elapsed >= 30.0:
            slow.append((s.index, elapsed))
    assert sum(within) >= 24, within
    assert not slow, slow
