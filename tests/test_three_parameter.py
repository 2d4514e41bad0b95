"""Three-parameter (Zener, relaxation) struts: analytic limits and the independent oracle.

A three-parameter strut is the spring k beside a damper c that sits in series with a spring k_s
(the D-strut class). With the elongation e and the damper's elongation delta (a massless node),
the tension is f = k e + k_s (e - delta), c delta' = k_s (e - delta), so

    z(s) = k + k_s c s / (k_s + c s),          N = k_s / k,

and k_s = inf is the two-parameter strut k + c s.

Single axis (derived here). On the symmetric cubic hexapod with equal struts, the payload mass
centre at o_u, the bus mass centre at o_b and the arrays rigid, vertical translation decouples:
every strut has s_z^2 = 1/3, sum s_i s_i^T = 2 E_3 (docs/model.md, "Strut geometry"), and the
3-fold symmetry and the x-z mirror cancel the forces and moments that z motion would put on any
other coordinate. Payload m_p and bus m_b (both free) are then joined by Z(s) = 2 z(s), and the
force reaching the bus per unit force on the payload is

    G_zz(s) = r Z / (mu s^2 + Z),   r = m_b / (m_p + m_b),  mu = m_p m_b / (m_p + m_b):

the rigid-base transmissibility T = Z / (mu s^2 + Z) of the reduced mass, times the bus's share
of the load. With K = 2k, K_s = 2k_s, C = 2c, w_0^2 = K / mu (derived here):

    |T|^2 = [(K K_s)^2 + w^2 C^2 (K + K_s)^2] / [K_s^2 (K - mu w^2)^2 + w^2 C^2 (K + K_s - mu w^2)^2]

- fixed point: |T| does not depend on C where K / |K - mu w^2| = (K + K_s) / |K + K_s - mu w^2|,
  i.e. w_f^2 = w_0^2 2 (1 + N) / (2 + N), with |T(w_f)| = 1 + 2 / N;
- optimal damping: d|T|^2/dw^2 = 0 at w_f gives C_opt^2 = K mu N^2 (2 + N) / (2 (1 + N)^2),
  i.e. xi_opt = C_opt / (2 sqrt(K mu)) = N sqrt(2 + N) / (2 sqrt(2) (1 + N)); every curve passes
  through the fixed point, so C_opt is also the damping that minimises the peak (peak = 1 + 2/N);
- roll-off: above the corner Z -> K + K_s (real), |T| ~ (K + K_s) / (mu w^2), -40 dB/decade;
  with k_s = inf, Z ~ C s and |T| ~ C / (mu w), -20 dB/decade.

The fixed point and the optimum are the classical relaxation-isolator results (Ruzicka and
Derby, "Influence of Damping in Vibration Isolation", Shock and Vibration Monograph SVM-7, 1971;
Preumont, "Vibration Control of Active Structures", the relaxation isolator). The closed forms
above were derived here and are checked numerically (the fixed point against a root of the
difference of two curves, the optimum against a minimisation of the exact peak), not copied from
a printed source.
"""

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq, minimize_scalar

from vipopt.design import paper_design
from vipopt.design_io import design_from_dict, design_to_toml, load_design
from vipopt.errors import DesignError
from vipopt.statespace import frequency_response
from vipopt.structure import build_model

from independent_model import (
    oracle_model, state_space, state_space_transmissibility, strut_complex_stiffness, transmissibility)

ROOT = Path(__file__).resolve().parents[1]
PAPER_DESIGN = ROOT / "studies" / "paper_design.toml"
TWO_PI = 2.0 * np.pi
METHODS = ("flexible", "direct", "statespace")

K_STRUT = 150_000.0  # N/m, Sect. 3.2
C_STRUT = 800.0  # N s/m, Sect. 3.2


# ----------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------

def zener(design, series_stiffness_n_per_m, stiffness_n_per_m=None, damping_n_s_per_m=None):
    """The design with three-parameter struts (scalar or per-strut values)."""
    s = design.struts
    n = s.count

    def per_strut(value, old):
        return old if value is None else np.broadcast_to(np.asarray(value, float), (n,)).copy()

    return design.replace(struts=dataclasses.replace(
        s, model="three_parameter",
        series_stiffness_n_per_m=per_strut(series_stiffness_n_per_m, None),
        stiffness_n_per_m=per_strut(stiffness_n_per_m, s.stiffness_n_per_m),
        damping_n_s_per_m=per_strut(damping_n_s_per_m, s.damping_n_s_per_m)))


def single_axis_design():
    """Cubic hexapod, equal struts, mass centres on the axis, arrays rigid: z decouples."""
    return paper_design().without_array_flexibility()


def _masses(design):
    mp, mb = float(design.payload.mass_kg), float(design.bus.mass_kg)
    return mp * mb / (mp + mb), mb / (mp + mb)  # mu, r


def analytic_gzz(design, freq_hz, k, c, ks):
    """G_zz = r Z / (mu s^2 + Z), Z = 2 z(s), for the single-axis design (module docstring)."""
    mu, r = _masses(design)
    s = 1j * TWO_PI * np.atleast_1d(np.asarray(freq_hz, float))
    Z = 2.0 * (k + c * s / (1.0 + c * s / ks))  # ks = inf: 2 (k + c s) exactly
    return r * Z / (mu * s**2 + Z)


def fixed_point(design, k, ks):
    """(f_f (Hz), |G_zz(f_f)|) of the single-axis design, the same for every c (derived here)."""
    mu, r = _masses(design)
    N = ks / k
    w0_sq = 2.0 * k / mu
    return math.sqrt(w0_sq * 2.0 * (1.0 + N) / (2.0 + N)) / TWO_PI, r * (1.0 + 2.0 / N)


def optimal_damping(design, k, ks):
    """Per-strut c that puts the maximum of |G_zz| at the fixed point (derived here).

    C_opt = 2 c_opt = sqrt(K mu) N sqrt((2 + N) / 2) / (1 + N), K = 2 k.
    """
    mu, _ = _masses(design)
    N = ks / k
    return 0.5 * math.sqrt(2.0 * k * mu) * N * math.sqrt((2.0 + N) / 2.0) / (1.0 + N)


def vipopt_gzz(design, freq_hz, method="flexible"):
    return frequency_response(build_model(design), np.atleast_1d(freq_hz), method)[:, 2, 2]


def peak(gzz, lo_hz, hi_hz, points=400):
    """max |G(f)| on [lo, hi]: a log grid, then Brent's method around the best grid point.

    Returns (peak, f_peak). The refinement makes it exact to round-off, which the optimal-damping
    test needs (the peak is quadratic in c around its minimum)."""
    f = np.geomspace(lo_hz, hi_hz, points)
    g = np.abs(gzz(f))
    i = int(np.argmax(g))
    a, b = f[max(i - 1, 0)], f[min(i + 1, points - 1)]
    res = minimize_scalar(lambda lf: -abs(gzz(np.exp(lf))[0]), bounds=(math.log(a), math.log(b)),
                          method="bounded", options={"xatol": 1e-12})
    return max(-res.fun, g[i]), float(np.exp(res.x))


def _rel(G, G_ref):
    """Frobenius-norm relative difference at each frequency."""
    return np.linalg.norm(G - G_ref, axis=(1, 2)) / np.linalg.norm(G_ref, axis=(1, 2))


# ----------------------------------------------------------------------------------------------
# The oracle on its own (runs without vipopt's three-parameter code)
# ----------------------------------------------------------------------------------------------

def test_oracle_series_stiffness_limit_and_state_space():
    """The oracle's two forms check each other; k_s -> inf is the two-parameter oracle.

    - k_s = 1e15: z - (k + j w c) = (w c)^2 / (k_s + j w c), so G moves by about w c / k_s
      relative (1.5e-8 at 3 kHz): measured 1.5e-8; asserted within 2 w c / k_s of the largest entry.
    - the direct solve (z(j w) in place of k + j w c) against the explicit realisation with each
      damper's elongation delta_i as a state (no z(s)): measured 1e-11 (norm) on the paper design.
    - python-control's StateSpace of that realisation gives the same response.
    """
    import control

    d = paper_design()
    f = np.geomspace(0.3, 3000.0, 25)
    G2 = transmissibility(oracle_model(d), f)
    G15 = transmissibility(oracle_model(d, series_stiffness_n_per_m=1e15), f)
    bound = 2 * TWO_PI * f * C_STRUT / 1e15
    assert np.all(np.abs(G15 - G2).max(axis=(1, 2)) <= bound * np.abs(G2).max(axis=(1, 2)))
    assert np.abs(G15 - G2)[-1].max() > 0.1 * bound[-1] * np.abs(G2[-1]).max()  # k_s is used (above round-off)
    oracle_inf = oracle_model(d, series_stiffness_n_per_m=np.inf)
    assert np.array_equal(transmissibility(oracle_inf, f), G2)  # z = k + j w c exactly

    ks = np.array([3e5, 4e5, 6e5, 8e5, 1e6, 2e6])
    o3 = oracle_model(d.with_struts(damping_n_s_per_m=[600.0, 700.0, 800.0, 900.0, 1000.0, 1100.0]),
                      series_stiffness_n_per_m=ks)
    G3 = transmissibility(o3, f)
    assert _rel(G3, G2).max() > 0.1  # a different isolator
    assert _rel(state_space_transmissibility(o3, f), G3).max() < 1e-9
    A, B, C, D = state_space(o3)
    assert A.shape[0] == 2 * o3.M.shape[0] + 6  # one state per damper
    sys = control.ss(A, B, C, D)
    H = np.moveaxis(sys(1j * TWO_PI * f), 2, 0)
    assert _rel(H, G3).max() < 1e-9
    # mixed: two-parameter struts (k_s = inf) keep their dashpot on the elongation rate
    om = oracle_model(d, series_stiffness_n_per_m=[np.inf, 4e5, np.inf, 8e5, 1e6, np.inf])
    assert state_space(om)[0].shape[0] == 2 * om.M.shape[0] + 3
    assert _rel(state_space_transmissibility(om, f), transmissibility(om, f)).max() < 1e-9
    assert _rel(state_space_transmissibility(oracle_inf, f), G2).max() < 1e-9


def test_oracle_single_axis_is_the_analytic_zener_isolator():
    """The oracle's G_zz is the analytic free-free relaxation isolator (derived in the module
    docstring) and z decouples from the other five directions: measured 1e-11."""
    d = single_axis_design()
    ks = 4 * K_STRUT
    f = np.geomspace(0.01, 1e4, 121)
    G = transmissibility(oracle_model(d, series_stiffness_n_per_m=ks), f)
    assert_allclose(G[:, 2, 2], analytic_gzz(d, f, K_STRUT, C_STRUT, ks), rtol=1e-9)
    others = [0, 1, 3, 4, 5]
    assert np.abs(G[:, others, 2]).max() < 1e-9 and np.abs(G[:, 2, others]).max() < 1e-9


def test_analytic_fixed_point_and_optimum_on_the_formula():
    """The closed forms against the analytic curve itself, for N = 1, 4, 9: two curves of very
    different c cross at f_f (a root found by Brent's method), and the damping that minimises the
    exact peak is c_opt, whose peak is 1 + 2/N at f_f."""
    d = single_axis_design()
    for N in (1.0, 4.0, 9.0):
        ks = N * K_STRUT
        f_f, g_f = fixed_point(d, K_STRUT, ks)
        mu, _ = _masses(d)
        w0 = math.sqrt(2 * K_STRUT / mu) / TWO_PI
        diff = lambda f: abs(analytic_gzz(d, f, K_STRUT, 100.0, ks)[0]) - abs(analytic_gzz(d, f, K_STRUT, 1e5, ks)[0])
        assert_allclose(brentq(diff, 1.001 * w0, 0.999 * w0 * math.sqrt(1 + N), xtol=1e-14), f_f, rtol=1e-9)
        c_opt = optimal_damping(d, K_STRUT, ks)
        pk = lambda lc: peak(lambda f: analytic_gzz(d, f, K_STRUT, math.exp(lc), ks), 0.5 * w0, 2 * w0 * math.sqrt(1 + N))[0]
        res = minimize_scalar(pk, bounds=(math.log(c_opt / 10), math.log(c_opt * 10)), method="bounded",
                              options={"xatol": 1e-9})
        assert_allclose(math.exp(res.x), c_opt, rtol=1e-4)
        g_pk, f_pk = peak(lambda f: analytic_gzz(d, f, K_STRUT, c_opt, ks), 0.5 * w0, 2 * w0 * math.sqrt(1 + N))
        assert_allclose(g_pk, g_f, rtol=1e-10)
        assert_allclose(f_pk, f_f, rtol=1e-4)


# ----------------------------------------------------------------------------------------------
# vipopt against the analytic single-axis limit
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("N", [0.5, 4.0, 20.0])
def test_single_axis_matches_analytic_zener_isolator(N):
    """vipopt's G_zz on the decoupled single-axis design against r Z / (mu s^2 + Z), 0.01 Hz to
    10 kHz, every method; the other entries of row and column z vanish."""
    d = single_axis_design()
    ks = N * K_STRUT
    design = zener(d, ks)
    assert design.struts.model == "three_parameter"
    assert_allclose(design.struts.series_stiffness_n_per_m, np.full(6, ks), rtol=0)
    f = np.geomspace(0.01, 1e4, 121)
    ref = analytic_gzz(d, f, K_STRUT, C_STRUT, ks)
    for method in METHODS:
        G = frequency_response(build_model(design), f, method)
        assert_allclose(G[:, 2, 2], ref, rtol=1e-8, err_msg=method)
        assert np.abs(G[:, [0, 1, 3, 4, 5], 2]).max() < 1e-8, method
        assert np.abs(G[:, 2, [0, 1, 3, 4, 5]]).max() < 1e-8, method
    # and it is not the two-parameter isolator with the same k and c
    assert np.abs(vipopt_gzz(d, f) / ref - 1).max() > 0.1


@pytest.mark.parametrize("N", [1.0, 4.0])
def test_every_damping_curve_passes_through_the_fixed_point(N):
    """|G_zz| at f_f = f_0 sqrt(2 (1 + N) / (2 + N)) is r (1 + 2 / N) for c from 30 to 3e5 N s/m
    (derived here, module docstring), while beside it the curves differ by more than 5 %."""
    d = single_axis_design()
    ks = N * K_STRUT
    f_f, g_f = fixed_point(d, K_STRUT, ks)
    dampings = np.geomspace(30.0, 3e5, 7)
    at = np.array([abs(vipopt_gzz(zener(d, ks, damping_n_s_per_m=c), f_f)[0]) for c in dampings])
    assert_allclose(at, g_f, rtol=1e-9)
    for beside in (0.9 * f_f, 1.1 * f_f):
        g = np.array([abs(vipopt_gzz(zener(d, ks, damping_n_s_per_m=c), beside)[0]) for c in dampings])
        assert g.max() / g.min() > 1.05


@pytest.mark.parametrize("N", [1.0, 4.0])
def test_optimal_damping_puts_the_peak_at_the_fixed_point(N):
    """The c that minimises the exact peak of vipopt's |G_zz| (Brent over log c, each peak refined
    by Brent over frequency) is c_opt = sqrt(2 k mu) N sqrt((2 + N)/2) / (2 (1 + N)) per strut
    (derived here), and its peak is the fixed point's r (1 + 2/N) at f_f."""
    d = single_axis_design()
    ks = N * K_STRUT
    f_f, g_f = fixed_point(d, K_STRUT, ks)
    c_opt = optimal_damping(d, K_STRUT, ks)
    mu, _ = _masses(d)
    f0 = math.sqrt(2 * K_STRUT / mu) / TWO_PI

    def vip_peak(c):
        model = build_model(zener(d, ks, damping_n_s_per_m=c))
        return peak(lambda f: frequency_response(model, np.atleast_1d(f))[:, 2, 2], 0.5 * f0, 2 * f0 * math.sqrt(1 + N))

    res = minimize_scalar(lambda lc: vip_peak(math.exp(lc))[0], bounds=(math.log(c_opt / 10), math.log(10 * c_opt)),
                          method="bounded", options={"xatol": 1e-9})
    assert_allclose(math.exp(res.x), c_opt, rtol=1e-4)
    g_pk, f_pk = vip_peak(c_opt)
    assert_allclose(g_pk, g_f, rtol=1e-9)
    assert_allclose(f_pk, f_f, rtol=1e-4)
    assert vip_peak(0.7 * c_opt)[0] > g_f * (1 + 1e-3) and vip_peak(1.4 * c_opt)[0] > g_f * (1 + 1e-3)


def test_roll_off_is_40_db_per_decade_against_20_for_two_parameter():
    """Average slope of log|G_zz| over 10x to 100x the corner f_c = sqrt((K + K_s) / mu) / 2 pi,
    three-parameter at c_opt with N = 4: analytic -1.98, about -2 (-40 dB/decade); two-parameter
    with the same c: about -1 (-20 dB/decade). vipopt's slopes equal the analytic ones to 1e-9."""
    d = single_axis_design()
    ks = 4 * K_STRUT
    c = optimal_damping(d, K_STRUT, ks)
    mu, _ = _masses(d)
    f_c = math.sqrt(2 * (K_STRUT + ks) / mu) / TWO_PI
    f = np.array([10 * f_c, 100 * f_c])

    def slope(g):
        return math.log10(abs(g[1]) / abs(g[0]))  # per decade of frequency

    s3 = slope(vipopt_gzz(zener(d, ks, damping_n_s_per_m=c), f))
    s2 = slope(vipopt_gzz(d.with_struts(damping_n_s_per_m=c), f))
    assert_allclose(s3, slope(analytic_gzz(d, f, K_STRUT, c, ks)), atol=1e-9)
    assert_allclose(s2, slope(analytic_gzz(d, f, K_STRUT, c, np.inf)), atol=1e-9)
    assert abs(20 * s3 + 40) < 1.0, 20 * s3
    assert abs(20 * s2 + 20) < 1.0, 20 * s2


# ----------------------------------------------------------------------------------------------
# The two-parameter limit
# ----------------------------------------------------------------------------------------------

FREQ_HZ = np.geomspace(0.3, 3000.0, 13)


def test_infinite_series_stiffness_is_the_two_parameter_model():
    """k_s = inf gives today's k + c s: G from every method within 1e-14 of the two-parameter
    model's largest entry (bit for bit expected), and the same requirement values."""
    import vipopt

    d = paper_design()
    d_inf = zener(d, np.inf)
    assert np.all(np.isinf(d_inf.struts.series_stiffness_n_per_m))
    m2, m_inf = build_model(d), build_model(d_inf)
    for method in METHODS:
        G2 = frequency_response(m2, FREQ_HZ, method)
        G_inf = frequency_response(m_inf, FREQ_HZ, method)
        err = np.abs(G_inf - G2).max(axis=(1, 2)) / np.abs(G2).max(axis=(1, 2))
        assert err.max() <= 1e-14, (method, err.max())
    e2, e_inf = vipopt.evaluate(d), vipopt.evaluate(d_inf)
    for a, b in zip(e2.requirements, e_inf.requirements):
        assert a.name == b.name
        assert_allclose(b.value, a.value, rtol=1e-12, atol=1e-14, err_msg=a.name)


def test_large_series_stiffness_converges_as_one_over_ks():
    """z - (k + j w c) = (w c)^2 / (k_s + j w c): the error falls ten-fold per decade of k_s
    (k_s = 1e8, 1e9, 1e10 N/m; ratios 10 within 5 %)."""
    d = paper_design()
    G2 = frequency_response(build_model(d), FREQ_HZ)
    errs = []
    for ks in (1e8, 1e9, 1e10):
        G = frequency_response(build_model(zener(d, ks)), FREQ_HZ)
        errs.append(np.linalg.norm(G - G2) / np.linalg.norm(G2))
    errs = np.array(errs)
    assert errs[0] < 1e-2
    assert_allclose(errs[:-1] / errs[1:], 10.0, rtol=0.05)


# ----------------------------------------------------------------------------------------------
# vipopt against the independent oracle, everything asymmetric
# ----------------------------------------------------------------------------------------------

K_PER_STRUT = [1.2e5, 1.5e5, 1.8e5, 1.35e5, 1.65e5, 2.0e5]
C_PER_STRUT = [600.0, 700.0, 800.0, 900.0, 1000.0, 1100.0]
KS_PER_STRUT = [3e5, 4.5e5, 6e5, 9e5, 1.5e6, 2.5e6]


def asymmetric_design():
    """Paper design with its flexible arrays, per-strut k, c, k_s all different and the payload
    mass centre off the axis."""
    d = paper_design()
    d = d.replace(payload=dataclasses.replace(d.payload, mass_centre_offset_m=np.array([0.03, -0.02, 0.15])))
    return zener(d, KS_PER_STRUT, K_PER_STRUT, C_PER_STRUT)


def test_asymmetric_design_matches_oracle():
    """Every method, and the python-control realisation (which feeds margins, KYP and the batched
    path), against the oracle's direct solve with z_i(j w). Two-parameter vipopt against the oracle
    measures 7e-12 (norm) on this design; asserted 1e-8 (norm) and the cross-check's entrywise
    1e-7 with a 1e-9 floor (tests/test_crosscheck.py). The oracle's two forms agree first."""
    design = asymmetric_design()
    assert_allclose(design.struts.series_stiffness_n_per_m, KS_PER_STRUT, rtol=0)
    oracle = oracle_model(design)
    assert_allclose(oracle.ks, KS_PER_STRUT, rtol=0)  # the oracle read the design's k_s
    f = np.unique(np.concatenate([FREQ_HZ, np.geomspace(50.0, 500.0, 7)]))  # around k_s / (2 pi c)
    G_ref = transmissibility(oracle, f)
    assert _rel(state_space_transmissibility(oracle, f), G_ref).max() < 1e-9
    model = build_model(design)
    floor = 1e-9 * np.abs(G_ref).max(axis=(1, 2), keepdims=True)
    sys = model.to_control()
    responses = {m: frequency_response(model, f, m) for m in METHODS}
    responses["to_control"] = np.moveaxis(sys(1j * TWO_PI * f), 2, 0)
    for name, G in responses.items():
        assert _rel(G, G_ref).max() < 1e-8, (name, _rel(G, G_ref).max())
        assert np.all(np.abs(G - G_ref) <= 1e-7 * np.abs(G_ref) + floor), name
    # the comparison tells three-parameter struts from two-parameter ones
    assert _rel(transmissibility(oracle_model(design, series_stiffness_n_per_m=np.inf), f), G_ref).max() > 0.05


def test_zero_frequency_is_the_rigid_body_share():
    """At 0 Hz no strut force depends on the strut model (z(0) = k and the load is shared by the
    masses alone), so G(0) of the three-parameter design is the two-parameter one: the flexible
    method is exact at 0 Hz (docs/model.md, "Free-floating realisation") with the dampers' nodes
    too."""
    design = asymmetric_design()
    two = design.replace(struts=dataclasses.replace(
        design.struts, model="two_parameter", series_stiffness_n_per_m=None))
    G0 = frequency_response(build_model(design), [0.0])[0]
    G0_two = frequency_response(build_model(two), [0.0])[0]
    assert_allclose(G0, G0_two, rtol=0, atol=1e-10 * np.abs(G0_two).max())


def test_isolation_requirement_of_a_three_parameter_design_matches_oracle():
    """The isolation values that ``evaluate`` reports (exact band peak above 100 Hz) equal the
    oracle's |G_ii| maximised over 100 Hz to 20 kHz (grid, then Brent)."""
    import vipopt

    design = asymmetric_design()
    oracle = oracle_model(design)
    result = vipopt.evaluate(design)
    values = {r.name: r.value for r in result.requirements}
    for i, direction in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        ref, _ = peak(lambda f: transmissibility(oracle, f)[:, i, i], 100.0, 2e4, points=200)
        assert_allclose(values[f"isolation_{direction}"], ref, rtol=1e-7, err_msg=direction)


@pytest.mark.slow
def test_kyp_certificate_of_a_three_parameter_design():
    """The KYP certificate (``vipopt certify``, on the flexible realisation with the dampers'
    nodes) of the theta_z isolation bound is tight on the oracle's band peak: measured 0.052387
    against 0.0523870. Slow: 1.7 s on a quiet machine, 10 s beside a running suite."""
    from vipopt.certify import certify_design

    design = zener(paper_design(), 4 * K_STRUT)
    ref, _ = peak(lambda f: transmissibility(oracle_model(design), f)[:, 5, 5], 100.0, 2e4, points=200)
    (cert,) = certify_design(design, ["rz"])
    assert_allclose(cert.exact_peak, ref, rtol=1e-7)
    assert ref * (1 - 1e-9) <= cert.certified_bound <= ref * (1 + 1e-4), cert


def _oracle_bus_rate_phasors(oracle, cmg, gimbal_angles_rad):
    """Open-loop bus-rate phasors j w theta_b at each rotor harmonic from the oracle's direct
    solve with z_i(j w); the imbalance wrench on the payload about o_u (Eqs. 5-6)."""
    from vipopt.cmg import imbalance_phasors

    D = imbalance_phasors(cmg, gimbal_angles_rad)
    out = []
    for k, w in enumerate(cmg.rotor_speed_rad_s * cmg.harmonic_numbers):
        z = strut_complex_stiffness(oracle.k, oracle.c, oracle.ks, w)
        Z = -w**2 * oracle.M + 1j * w * oracle.C + oracle.K + oracle.J.T @ ((z - oracle.k - 1j * w * oracle.c)[:, None]
                                                                            * oracle.J)
        out.append(1j * w * np.linalg.solve(Z, oracle.B @ D[k])[9:12])
    return np.array(out)


def test_time_domain_jitter_of_a_three_parameter_design_matches_oracle():
    """The time-domain simulation (its own exact discretisation of the structure) carries the
    dampers' nodes: its steady bus-rate phasor at the rotor frequency (100 Hz) against the
    oracle's open-loop solve; the 0.5 Hz attitude loop changes it by well under 1 %. Measured on
    the two-parameter paper design: 8e-4; asserted 1e-2, while three-parameter struts (N = 4)
    change the phasor by 63 %. The jitter analysis's harmonic solve (no controller) to 1e-7."""
    from vipopt.simulation import harmonic_rate_response, simulate

    design = zener(paper_design(), 4 * K_STRUT)
    res = simulate(design, 3.0, mounting="vip", initial_attitude_deg=(0, 0, 0))
    delta = res.gimbal_angles_rad[-1]
    oracle = oracle_model(design)
    ref = _oracle_bus_rate_phasors(oracle, design.cmg, delta)
    two = _oracle_bus_rate_phasors(oracle_model(design, series_stiffness_n_per_m=np.inf), design.cmg, delta)
    assert np.all(np.abs(two - ref) > 0.3 * np.abs(ref))  # the check tells the strut models apart
    sim = res.jitter(2.0).phasors_rad_s
    assert np.all(np.abs(sim - ref) < 1e-2 * np.abs(ref)), (sim, ref)
    _, lib = harmonic_rate_response(design, "vip", delta, controller=False)
    assert_allclose(lib, ref, rtol=1e-7)


def test_symbolic_co_design_model_is_three_parameter():
    """The co-design's CasADi model (optimize.SymbolicModel, what IPOPT optimises) of a
    three-parameter design gives the numeric G(j w) to 1e-10 (as tests/test_optimize.py asks of
    two-parameter designs), not the two-parameter one (66 % away at 100 Hz for N = 4)."""
    ca = pytest.importorskip("casadi")
    from vipopt.optimize import SymbolicModel

    design = zener(paper_design(), 4 * K_STRUT)
    k, c = ca.MX.sym("k", 6), ca.MX.sym("c", 6)
    f0, zeta = ca.MX.sym("f0"), ca.MX.sym("zeta")
    sym = SymbolicModel(design, k, c, f0, zeta)
    args = [design.struts.stiffness_n_per_m, design.struts.damping_n_s_per_m,
            float(design.arrays[0].frequencies_hz[0]), float(design.arrays[0].damping_ratio[0])]
    f = np.array([1.0, 10.0, 100.0])
    G_num = frequency_response(build_model(design), f)
    for fi, Gn in zip(f, G_num):
        Gr, Gi = ca.Function("G", [k, c, f0, zeta], list(sym.transmissibility(TWO_PI * fi)))(*args)
        G = np.array(Gr) + 1j * np.array(Gi)
        assert_allclose(G, Gn, rtol=1e-10, atol=1e-10 * np.abs(Gn).max(), err_msg=f"{fi} Hz")


def test_series_stiffness_is_a_co_design_variable():
    """``strut_series_stiffness_n_per_m`` is accepted as a co-design variable (the spec's
    parameter/sweep/co-design key)."""
    pytest.importorskip("casadi")
    from vipopt.optimize import CoDesignProblem, DesignVariable

    CoDesignProblem(zener(paper_design(), 4 * K_STRUT),
                    [DesignVariable("strut_series_stiffness_n_per_m", 1e5, 1e7)], objective="min_isolation_peak")


# ----------------------------------------------------------------------------------------------
# Design files, the CLI and parameters
# ----------------------------------------------------------------------------------------------

def _paper_text():
    return PAPER_DESIGN.read_text()


def _struts_text(*lines, damping=None):
    """The paper design file with lines added to [struts] (and the damping line replaced)."""
    text = _paper_text()
    if damping is not None:
        old = "damping_n_s_per_m = [800.0, 800.0, 800.0, 800.0, 800.0, 800.0]"
        assert old in text
        text = text.replace(old, "damping_n_s_per_m = " + damping)
    assert "[struts]\n" in text
    return text.replace("[struts]\n", "[struts]\n" + "".join(line + "\n" for line in lines), 1)


def _write(tmp_path, text, name="design.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


KS_TEXT = "series_stiffness_n_per_m = [300000.0, 450000.0, 600000.0, 900000.0, 1500000.0, 2500000.0]"


def test_design_file_round_trip(tmp_path):
    """A three-parameter design file loads, is written back with its model and k_s, and reloads
    to the same design and response; a scalar k_s stands for every strut; inf is two-parameter."""
    path = _write(tmp_path, _struts_text('model = "three_parameter"', KS_TEXT))
    design = load_design(path)
    assert design.struts.model == "three_parameter"
    assert_allclose(design.struts.series_stiffness_n_per_m, KS_PER_STRUT, rtol=0)
    text = design_to_toml(design)
    assert "three_parameter" in text and "series_stiffness_n_per_m" in text
    again = design_from_dict(tomllib.loads(text), "<round trip>")
    assert again.struts.model == "three_parameter"
    assert np.array_equal(again.struts.series_stiffness_n_per_m, design.struts.series_stiffness_n_per_m)
    G = frequency_response(build_model(design), FREQ_HZ)
    assert np.array_equal(frequency_response(build_model(again), FREQ_HZ), G)
    assert_allclose(G, transmissibility(oracle_model(design), FREQ_HZ), rtol=1e-7,
                    atol=1e-9 * np.abs(G).max())

    scalar = load_design(_write(tmp_path, _struts_text('model = "three_parameter"',
                                                       "series_stiffness_n_per_m = 600000.0"), "scalar.toml"))
    assert_allclose(scalar.struts.series_stiffness_n_per_m, np.full(6, 6e5), rtol=0)

    inf = load_design(_write(tmp_path, _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = inf"),
                             "inf.toml"))
    assert np.all(np.isinf(inf.struts.series_stiffness_n_per_m))
    G_inf = frequency_response(build_model(inf), FREQ_HZ)
    G2 = frequency_response(build_model(paper_design()), FREQ_HZ)
    assert np.abs(G_inf - G2).max() <= 1e-14 * np.abs(G2).max()
    inf_again = design_from_dict(tomllib.loads(design_to_toml(inf)), "<round trip>")
    assert np.all(np.isinf(inf_again.struts.series_stiffness_n_per_m))

    # the two-parameter default is written without a series stiffness and reloads
    two = design_from_dict(tomllib.loads(design_to_toml(paper_design())), "<round trip>")
    assert two.struts.model == "two_parameter"
    explicit = load_design(_write(tmp_path, _struts_text('model = "two_parameter"'), "two.toml"))
    assert np.array_equal(frequency_response(build_model(explicit), FREQ_HZ), G2)


def test_cli_check_and_evaluate_run_on_a_three_parameter_design(tmp_path, capsys):
    import json

    from vipopt.cli import main

    path = _write(tmp_path, _struts_text('model = "three_parameter"', KS_TEXT))
    assert main(["evaluate", str(path), "--json"]) == 0
    out = capsys.readouterr()
    data = json.loads(out.out)
    assert out.err == "" or "Traceback" not in out.err
    assert main(["evaluate", str(PAPER_DESIGN), "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert data["isolation_peak"]["rz"] != paper["isolation_peak"]["rz"]  # the series springs are used
    ref, _ = peak(lambda f: transmissibility(oracle_model(load_design(path)), f)[:, 5, 5], 100.0, 2e4, points=200)
    assert_allclose(data["isolation_peak"]["rz"], ref, rtol=1e-7)
    code = main(["check", str(path)])
    out = capsys.readouterr()
    assert code in (0, 1) and "Traceback" not in out.err
    assert ("FAIL" in out.out) == (code == 1)
    assert main(["show", str(path)]) == 0  # every default written out, and it reads back
    shown = design_from_dict(tomllib.loads(capsys.readouterr().out), "<show>")
    assert shown.struts.model == "three_parameter"
    assert_allclose(shown.struts.series_stiffness_n_per_m, KS_PER_STRUT, rtol=0)


# Each refusal names the key and what was expected; "unknown key" (today's answer to both new
# keys, whose message lists damping_n_s_per_m among the allowed keys) does not count.
BAD = {
    "series stiffness beside the default two-parameter model": (
        _struts_text(KS_TEXT), ("series_stiffness_n_per_m", "model")),
    "series stiffness beside model = two_parameter": (
        _struts_text('model = "two_parameter"', KS_TEXT), ("series_stiffness_n_per_m", "model")),
    "three_parameter without series stiffness": (
        _struts_text('model = "three_parameter"'), ("series_stiffness_n_per_m",)),
    "negative series stiffness": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = -600000.0"),
        ("[struts] series_stiffness_n_per_m", "positive")),
    "one negative series stiffness": (
        _struts_text('model = "three_parameter"', KS_TEXT.replace("900000.0", "-900000.0")),
        ("[struts] series_stiffness_n_per_m", "positive")),
    "zero series stiffness": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = 0.0"),
        ("[struts] series_stiffness_n_per_m", "positive")),
    "nan series stiffness": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = nan"),
        ("[struts] series_stiffness_n_per_m",)),
    "five series stiffnesses for six struts": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = [1e6, 1e6, 1e6, 1e6, 1e6]"),
        ("[struts] series_stiffness_n_per_m",)),
    "wrong model name": (
        _struts_text('model = "zener"', "series_stiffness_n_per_m = 600000.0"),
        ("[struts] model", "three_parameter", "zener")),
    "model not a string": (
        _struts_text("model = 3", "series_stiffness_n_per_m = 600000.0"), ("[struts] model",)),
    "three_parameter with zero damping": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = 600000.0",
                     damping="[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"), ("damping_n_s_per_m",)),
    "three_parameter with one strut undamped": (
        _struts_text('model = "three_parameter"', "series_stiffness_n_per_m = 600000.0",
                     damping="[800.0, 800.0, 0.0, 800.0, 800.0, 800.0]"), ("damping_n_s_per_m",)),
}


@pytest.mark.parametrize("what", list(BAD))
def test_bad_three_parameter_input_is_one_line_exit_2(tmp_path, capsys, what):
    from vipopt.cli import main

    text, fragments = BAD[what]
    path = _write(tmp_path, text)
    code = main(["check", str(path)])
    out = capsys.readouterr()
    assert code == 2, out.err
    assert out.out == ""
    assert out.err.count("\n") == 1 and out.err.startswith("vipopt: error: "), out.err
    assert str(path) in out.err and "Traceback" not in out.err, out.err
    assert "unknown key" not in out.err, out.err
    for fragment in fragments:
        assert fragment in out.err, (fragment, out.err)


def test_python_api_refuses_three_parameter_without_damping():
    d = paper_design()
    with pytest.raises(DesignError, match="damping_n_s_per_m"):
        zener(d, 6e5, damping_n_s_per_m=0.0)
    with pytest.raises(DesignError, match="series_stiffness_n_per_m"):
        zener(d, -6e5)
    with pytest.raises(DesignError, match="model"):
        d.replace(struts=dataclasses.replace(d.struts, model="four_parameter"))


def test_with_struts_changes_the_series_stiffness():
    design = zener(paper_design(), 6e5)
    changed = design.with_struts(series_stiffness_n_per_m=[3e5, 4e5, 5e5, 6e5, 7e5, 8e5])
    assert changed.struts.model == "three_parameter"
    assert_allclose(changed.struts.series_stiffness_n_per_m, [3e5, 4e5, 5e5, 6e5, 7e5, 8e5], rtol=0)
    assert np.array_equal(changed.struts.stiffness_n_per_m, design.struts.stiffness_n_per_m)
    assert np.array_equal(changed.struts.damping_n_s_per_m, design.struts.damping_n_s_per_m)
    scalar = design.with_struts(series_stiffness_n_per_m=9e5)
    assert_allclose(scalar.struts.series_stiffness_n_per_m, np.full(6, 9e5), rtol=0)
    assert_allclose(frequency_response(build_model(changed), FREQ_HZ),
                    transmissibility(oracle_model(changed), FREQ_HZ), rtol=1e-7,
                    atol=1e-9 * np.abs(transmissibility(oracle_model(changed), FREQ_HZ)).max())


def test_series_stiffness_parameter_and_alias():
    """``strut_series_stiffness_n_per_m`` (alias ``struts.series_stiffness_n_per_m``) sets every
    strut's k_s, and a sweep over it (batched path) gives the single-design requirement values."""
    import vipopt
    from vipopt.parameters import apply_parameters, check_parameter, evaluate_points, parameter_names

    assert "strut_series_stiffness_n_per_m" in parameter_names()
    assert check_parameter("struts.series_stiffness_n_per_m", "<t>", "names") == "strut_series_stiffness_n_per_m"
    base = zener(paper_design(), 6e5)
    changed = apply_parameters(base, {"strut_series_stiffness_n_per_m": 4e5})
    assert_allclose(changed.struts.series_stiffness_n_per_m, np.full(6, 4e5), rtol=0)
    sweeps = {"strut_series_stiffness_n_per_m": lambda v: base.with_struts(series_stiffness_n_per_m=v),
              # batch parameters on a three-parameter base: the batched path must keep its k_s
              "strut_damping_n_s_per_m": lambda v: base.with_struts(damping_n_s_per_m=v),
              "strut_stiffness_n_per_m": lambda v: base.with_struts(stiffness_n_per_m=v)}
    values = {"strut_series_stiffness_n_per_m": (3e5, 1.2e6), "strut_damping_n_s_per_m": (500.0, 1500.0),
              "strut_stiffness_n_per_m": (1e5, 2e5)}
    for name, single_design in sweeps.items():
        table = evaluate_points(base, [name], [[v] for v in values[name]], backend="serial")
        assert list(table["status"]) == ["ok", "ok"], name
        for row, v in zip(table.to_dict("records"), values[name]):
            single = vipopt.evaluate(single_design(v))
            for r in single.requirements:
                if r.name.startswith(("isolation_", "torque_deviation_")):
                    assert_allclose(row[r.name], r.value, rtol=1e-7, err_msg=f"{r.name} at {name} = {v:g}")
