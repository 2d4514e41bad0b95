"""Cross-check vipopt's linear model against an independent implementation.

The oracle (``tests/independent_model.py``) was written without reading vipopt's model code. It
gets M from the kinetic energy of Gauss-quadrature point masses on each panel, the strut rows from
finite differences of the exact nonlinear strut lengths, its own cantilever modes, and G(j w) from
direct solves of (-w^2 M + j w C + K) X = B (Eqs. 7-14, seed paper).

Tolerances follow the oracle's numerical error, measured, not guessed:
- panel quadrature (48 x 6 Gauss points): M changes by < 1e-13 when refined to 80 x 8;
- strut rows (fourth-order central differences, step 1e-4 m or rad): error about 1e-12;
- so K agrees to about 5e-12 and G to about 1e-11 of its largest entry at each frequency
  (entries below about 1e-4 of the largest carry that absolute error, hence the floor on G).
Measured on the five designs below: M 2e-14, K 4e-12, eigenfrequencies 2e-12, G 1e-8 relative on
entries above 1e-4 of the largest and 1e-11 of the largest otherwise. The asserted limits (1e-10 on
M, 1e-9 on K and the eigenfrequencies, 1e-7 relative with a 1e-9 floor on G) leave a margin of more
than 100. ``test_tolerances_catch_small_errors`` shows they still reject an input error of one
part in 1e5.
"""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from vipopt.design import paper_design
from vipopt.statespace import frequency_response
from vipopt.structure import build_model

from independent_model import (
    _elongation_rows, natural_frequencies_hz, oracle_model, rigid_motion_basis, transmissibility)

FREQ_HZ = np.geomspace(0.3, 300.0, 10)
M_RTOL = 1e-10  # of sqrt(M_ii M_jj)
K_RTOL = 1e-9  # of sqrt(K_ii K_jj)
G_RTOL = 1e-7  # entrywise
G_FLOOR = 1e-9  # of the largest |G_ij| at the same frequency
FREQ_RTOL = 1e-9


def _perturbed_struts():
    return paper_design().with_struts(
        stiffness_n_per_m=[1.2e5, 1.5e5, 1.8e5, 1.35e5, 1.65e5, 2.0e5],
        damping_n_s_per_m=[600.0, 700.0, 800.0, 900.0, 1000.0, 1100.0],
    )


def _mass_centre_offsets():
    d = paper_design()
    return d.replace(
        payload=dataclasses.replace(d.payload, mass_centre_offset_m=np.array([0.03, -0.02, 0.15])),
        bus=dataclasses.replace(d.bus, mass_centre_offset_m=np.array([0.05, 0.04, -0.10])),
    )


def _general():
    """Everything off its symmetric default: tilted arrays of different sizes with five modes
    (two torsion), an off-axis base platform, a non-cubic joint-plane gap, a full payload inertia."""
    d = _mass_centre_offsets()
    arrays = []
    for j, a in enumerate(d.arrays):
        arrays.append(dataclasses.replace(
            a,
            rotation=Rotation.from_euler("zyx", [10.0 + 30.0 * j, 20.0, -15.0], degrees=True).as_matrix(),
            mode_kinds=("bending", "torsion", "bending", "torsion", "bending"),
            frequencies_hz=np.array([0.8, 3.9, 5.5, 11.0, 14.0]),
            damping_ratio=np.full(5, 0.01),
            span_m=2.0 + 0.3 * j, width_m=0.8 + 0.1 * j, mass_kg=30.0 + 5.0 * j,
        ))
    return d.replace(
        arrays=tuple(arrays),
        payload=dataclasses.replace(
            d.payload, inertia_kg_m2=np.array([[9.5, 0.3, -0.2], [0.3, 9.0, 0.1], [-0.2, 0.1, 18.0]])),
        bus=dataclasses.replace(d.bus, base_platform_offset_m=np.array([0.05, -0.03, 0.80])),
        struts=dataclasses.replace(d.struts, joint_plane_separation_m=0.4),
    ).with_struts(stiffness_n_per_m=[1.2e5, 1.5e5, 1.8e5, 1.35e5, 1.65e5, 2.0e5])


DESIGNS = {
    "paper": paper_design,
    "perturbed_struts": _perturbed_struts,
    "mass_centre_offsets": _mass_centre_offsets,
    "general": _general,
    "no_arrays": lambda: paper_design().without_array_flexibility(),
}


@pytest.fixture(scope="module", params=list(DESIGNS))
def pair(request):
    design = DESIGNS[request.param]()
    return design, oracle_model(design), build_model(design)


def _scaled(A, ref):
    d = np.sqrt(np.abs(np.diag(ref)))
    return A / np.outer(d, d)


def _g_mismatch(G, G_ref):
    """Largest |G - G_ref| / (G_RTOL |G_ref| + G_FLOOR max|G_ref(f)|); <= 1 passes."""
    floor = G_FLOOR * np.abs(G_ref).max(axis=(1, 2), keepdims=True)
    return float(np.max(np.abs(G - G_ref) / (G_RTOL * np.abs(G_ref) + floor)))


def test_transmissibility_matches_oracle(pair):
    design, oracle, model = pair
    G_ref = transmissibility(oracle, FREQ_HZ)
    G = frequency_response(model, FREQ_HZ)
    assert G.shape == (len(FREQ_HZ), 6, 6)
    floor = G_FLOOR * np.abs(G_ref).max(axis=(1, 2))
    for i, f in enumerate(FREQ_HZ):
        assert_allclose(G[i], G_ref[i], rtol=G_RTOL, atol=floor[i], err_msg=f"G(j w) at {f:.4g} Hz")


def test_mass_matrix_matches_oracle(pair):
    _, oracle, model = pair
    assert model.M.shape == oracle.M.shape
    # Modal columns compare with their signs: both implementations use the textbook shapes,
    # cosh - cos - sigma (sinh - sin) and sin((2n - 1) pi y / 2L), positive next to the hinge.
    # A failure confined to whole modal rows/columns with flipped sign would be a change of that
    # convention, not of the physics (G and the eigenfrequencies do not depend on it).
    assert_allclose(_scaled(model.M, oracle.M), _scaled(oracle.M, oracle.M), rtol=0, atol=M_RTOL)


def test_stiffness_matrix_matches_oracle(pair):
    _, oracle, model = pair
    assert model.K.shape == oracle.K.shape
    assert_allclose(_scaled(model.K, oracle.K), _scaled(oracle.K, oracle.K), rtol=0, atol=K_RTOL)


def test_natural_frequencies_match_oracle(pair):
    _, oracle, model = pair
    f_ref, rigid_ref = natural_frequencies_hz(oracle.M, oracle.K)
    f, rigid = natural_frequencies_hz(model.M, model.K)
    lam_max = (2 * np.pi * f_ref.max()) ** 2
    assert np.abs(rigid_ref).max() < 1e-9 * lam_max  # the oracle floats freely
    assert np.abs(rigid).max() < 1e-9 * lam_max  # six rigid-body modes in vipopt too
    assert_allclose(f, f_ref, rtol=FREQ_RTOL)


@pytest.mark.parametrize("name", ["paper", "general"])
def test_quasi_static_limit(name):
    """Analytic limit: far below every mode the system moves as one rigid body, so the bus takes
    the wrench that accelerates the bus alone, M_bus a, with a = (T^T M T)^-1 T^T B u and T the
    map from bus motion to all coordinates (payload carried rigidly about o_u = r_db + [0, 0, h]).
    The hybrid-coordinate arrays are already in the bus mass and stay undeformed in this limit."""
    design = DESIGNS[name]()
    oracle = oracle_model(design)
    T = np.zeros((oracle.M.shape[0], 6))
    T[:12] = rigid_motion_basis(design)  # the arrays undeformed
    accel = np.linalg.solve(T.T @ oracle.M @ T, T.T @ oracle.B)
    mb = oracle.M[6:12, 6:12]  # bus alone (arrays' coupling is in other columns)
    G_static = mb @ accel
    # G(w) = G_static + a w^2 + O(w^4): Richardson-extrapolate from f and 2 f. At f = 3 mHz the
    # O(w^4) remainder is about 1e-9 (lowest mode near 1 Hz) and the direct solve's round-off about
    # eps k / (w^2 m) = 1e-9; measured: oracle 3e-10, vipopt 4e-11 of max |G_static|.
    f = np.array([3e-3, 6e-3])
    for G in (transmissibility(oracle, f), frequency_response(build_model(design), f)):
        G0 = (4 * G[0] - G[1]) / 3
        assert_allclose(G0, G_static, rtol=0, atol=1e-8 * np.abs(G_static).max())


def _array_1(d, **changes):
    return d.replace(arrays=(dataclasses.replace(d.arrays[0], **changes),) + tuple(d.arrays[1:]))


PERTURBATIONS = {
    "strut 1 k x (1 + 1e-5)": lambda d: d.with_struts(
        stiffness_n_per_m=d.struts.stiffness_n_per_m * np.r_[1 + 1e-5, np.ones(5)]),
    "strut 1 c x (1 + 1e-5)": lambda d: d.with_struts(
        damping_n_s_per_m=d.struts.damping_n_s_per_m * np.r_[1 + 1e-5, np.ones(5)]),
    "joint planes h x (1 + 1e-5)": lambda d: d.replace(struts=dataclasses.replace(
        d.struts, joint_plane_separation_m=d.struts.joint_plane_separation_m * (1 + 1e-5))),
    "payload mass centre 0.1 mm": lambda d: d.replace(payload=dataclasses.replace(
        d.payload, mass_centre_offset_m=d.payload.mass_centre_offset_m + np.array([0.0, 0.0, 1e-4]))),
    "array 1 hinge 0.1 mm along y": lambda d: _array_1(
        d, position_m=d.arrays[0].position_m + np.array([0.0, 1e-4, 0.0])),
    "array 1 turned 1e-5 rad about z": lambda d: _array_1(
        d, rotation=Rotation.from_rotvec([0.0, 0.0, 1e-5]).as_matrix() @ d.arrays[0].rotation),
    "array 1 span x (1 + 1e-5)": lambda d: _array_1(d, span_m=d.arrays[0].span_m * (1 + 1e-5)),
    "array 1 width x (1 + 1e-5)": lambda d: _array_1(d, width_m=d.arrays[0].width_m * (1 + 1e-5)),
    "array 1 bending frequency x (1 + 1e-5)": lambda d: _array_1(
        d, frequencies_hz=d.arrays[0].frequencies_hz * np.r_[1 + 1e-5, 1, 1]),
    "array 1 torsion frequency x (1 + 1e-5)": lambda d: _array_1(
        d, frequencies_hz=d.arrays[0].frequencies_hz * np.r_[1, 1 + 1e-5, 1]),
}


def _mismatch(model, oracle, G, G_ref):
    """Worst of the three comparisons, each in units of its tolerance; <= 1 passes all."""
    m = np.abs(_scaled(model.M, oracle.M) - _scaled(oracle.M, oracle.M)).max() / M_RTOL
    k = np.abs(_scaled(model.K, oracle.K) - _scaled(oracle.K, oracle.K)).max() / K_RTOL
    return max(m, k, _g_mismatch(G, G_ref))


@pytest.mark.parametrize("what", list(PERTURBATIONS))
def test_tolerances_catch_small_errors(what):
    """The comparisons must reject an oracle built from inputs wrong by about 1e-5."""
    design = paper_design()
    model = build_model(design)
    G = frequency_response(model, FREQ_HZ)
    oracle = oracle_model(design)
    assert _mismatch(model, oracle, G, transmissibility(oracle, FREQ_HZ)) <= 1.0
    wrong = oracle_model(PERTURBATIONS[what](design))
    assert _mismatch(model, wrong, G, transmissibility(wrong, FREQ_HZ)) > 10.0


def test_oracle_quadrature_and_modes_converged():
    """The oracle's own numerics: modes orthonormal, quadrature and strut rows converged."""
    design = _general()
    coarse, fine = oracle_model(design), oracle_model(design, n_span=80, n_width=8)
    assert_allclose(coarse.M, fine.M, rtol=0, atol=1e-12)
    n_flex = coarse.M.shape[0] - 12
    assert_allclose(coarse.M[12:, 12:], np.eye(n_flex), atol=1e-12)  # int phi_k phi_l dm
    # Raw finite-difference strut rows already annihilate rigid motions to round-off, so the
    # oracle's projection onto their complement changes nothing but round-off.
    raw = _elongation_rows(design)
    assert np.abs(raw @ rigid_motion_basis(design)).max() < 1e-10
    assert_allclose(coarse.J[:, :12], raw, rtol=0, atol=1e-10)
    # Cubic hexapod (docs/model.md, "Strut geometry"): sum of s_i s_i^T = 2 E_3.
    S = oracle_model(paper_design()).W[:3]
    assert_allclose(S @ S.T, 2 * np.eye(3), atol=1e-14)
    # Uniform cantilever: second/first bending frequency ratio (b2/b1)^2 = 6.2669.
    from independent_model import beam_root
    assert_allclose((beam_root(2) / beam_root(1)) ** 2, 6.266893, rtol=1e-6)
