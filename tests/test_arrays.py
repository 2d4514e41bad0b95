import math

import numpy as np
from numpy.testing import assert_allclose

from vipopt.arrays import array_modal_matrices, cantilever_beta, cantilever_mode_shape, cantilever_sigma
from vipopt.design import SolarArray


def test_cantilever_roots_match_textbook():
    # Blevins, Formulas for natural frequency and mode shape, Table 8-1: 1.87510, 4.69409, 7.85476
    assert_allclose([cantilever_beta(n) for n in (1, 2, 3)], [1.8751041, 4.6940911, 7.8547574], rtol=1e-7)
    # frequency ratio of 2nd to 1st bending 6.267 (docs/model.md, "Independently checked numbers": 6.27)
    assert_allclose((cantilever_beta(2) / cantilever_beta(1)) ** 2, 6.2669, rtol=1e-4)


def test_mode_shapes_are_normalised_and_clamped():
    xi = np.linspace(0, 1, 20001)
    for n in (1, 2, 3):
        psi = cantilever_mode_shape(n, xi)
        assert_allclose(np.trapezoid(psi**2, xi), 1.0, rtol=1e-6)
        assert abs(psi[0]) < 1e-12
        assert_allclose(abs(psi[-1]), 2.0, rtol=1e-9)  # free-end value of the normalised shapes


def test_first_bending_effective_mass_fraction():
    # effective mass of the first cantilever mode is 61.3 % of the beam mass
    a = SolarArray(frequencies_hz=np.array([1.0]), damping_ratio=np.array([0.0]), mode_kinds=("bending",))
    P, H = array_modal_matrices(a)
    assert_allclose(P[0, 0] ** 2 / a.mass_kg, 0.6131, atol=1e-4)


def test_bending_integral_identity():
    # int_0^1 psi_n = 2 sigma_n / beta_n for the clamped-free beam, exactly
    for n in range(1, 13):
        a = SolarArray(frequencies_hz=np.arange(1.0, n + 1), damping_ratio=np.zeros(n), mode_kinds=("bending",) * n)
        P, _ = array_modal_matrices(a)
        assert_allclose(P[0, -1] / math.sqrt(a.mass_kg), 2 * cantilever_sigma(n) / cantilever_beta(n), rtol=1e-10)


def test_bending_modes_are_complete():
    # sum of effective masses over all modes -> panel mass; of effective inertia about the hinge -> m L^2 / 3
    n = 12
    a = SolarArray(frequencies_hz=np.arange(1.0, n + 1), damping_ratio=np.zeros(n), mode_kinds=("bending",) * n)
    P, H = array_modal_matrices(a)
    # tail of the mass sum from the asymptotic roots beta_k = (2k - 1) pi / 2, sigma_k -> 1
    tail = sum(4.0 / ((2 * k - 1) * math.pi / 2) ** 2 for k in range(n + 1, 200000))
    assert_allclose(np.sum(P[0] ** 2) / a.mass_kg + tail, 1.0, atol=1e-5)
    assert_allclose(np.sum(H[2] ** 2), a.mass_kg * a.span_m**2 / 3, rtol=1e-4)
    assert np.all(P[1:] == 0) and np.all(H[:2] == 0)


def test_torsion_modes_are_complete():
    # rotational inertia of the panel about its span axis is m W^2 / 12
    n = 40
    a = SolarArray(frequencies_hz=np.arange(1.0, n + 1), damping_ratio=np.zeros(n), mode_kinds=("torsion",) * n)
    P, H = array_modal_matrices(a)
    assert_allclose(np.sum(H[1] ** 2), a.mass_kg * a.width_m**2 / 12, rtol=1e-2)
    assert np.all(P == 0)


def test_explicit_modal_matrices_pass_through():
    P0 = np.array([[1.0, 0.5], [0.0, 0.2], [0.1, 0.0]])
    H0 = np.array([[0.0, 0.3], [2.0, 0.0], [-1.0, 0.1]])
    a = SolarArray(frequencies_hz=np.array([1.0, 2.0]), damping_ratio=np.full(2, 0.01), mode_kinds=None,
                   modal_momentum_sqrt_kg=P0, modal_angular_momentum_sqrt_kg_m=H0)
    P, H = array_modal_matrices(a)
    assert_allclose(P, P0)
    assert_allclose(H, H0)
