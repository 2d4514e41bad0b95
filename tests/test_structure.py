import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

from vipopt.design import paper_design
from vipopt.structure import build_model


def _random_design(seed):
    rng = np.random.default_rng(seed)
    d = paper_design().with_struts(stiffness_n_per_m=rng.uniform(5e4, 5e5, 6),
                                   damping_n_s_per_m=rng.uniform(100, 3000, 6))
    d = d.replace(payload=dataclasses.replace(d.payload, mass_centre_offset_m=rng.uniform(-0.1, 0.2, 3)),
                  bus=dataclasses.replace(d.bus, mass_centre_offset_m=rng.uniform(-0.05, 0.05, 3),
                                          base_platform_offset_m=np.array([0.05, -0.03, 0.8])))
    return d.with_arrays(fundamental_hz=rng.uniform(0.2, 3.0), damping_ratio=rng.uniform(0.001, 0.05))


@pytest.mark.parametrize("seed", [None, 1, 2])
def test_matrices_symmetric_and_definite(seed):
    d = paper_design() if seed is None else _random_design(seed)
    m = build_model(d)
    for mat in (m.M, m.C, m.K):
        assert_allclose(mat, mat.T, atol=1e-9 * np.abs(mat).max())
    assert np.linalg.eigvalsh(m.M).min() > 0
    eig_k = np.linalg.eigvalsh(m.K)
    assert eig_k.min() > -1e-9 * eig_k.max()


@pytest.mark.parametrize("seed", [None, 3])
def test_exactly_six_rigid_body_modes(seed):
    d = paper_design() if seed is None else _random_design(seed)
    m = build_model(d)
    eig_k = np.linalg.eigvalsh(m.K)
    tol = 1e-10 * eig_k.max()
    assert np.sum(np.abs(eig_k) < tol) == 6
    # the analytic rigid modes span that null space, of K and of C
    assert np.abs(m.K @ m.rigid_modes).max() < tol
    assert np.abs(m.C @ m.rigid_modes).max() < 1e-10 * np.abs(m.C).max()
    assert np.linalg.matrix_rank(m.rigid_modes) == 6


def test_output_matrices_are_the_bus_rows_of_the_strut_stiffness():
    # Eq. 12 against Eq. 11: the bus rows of K (translation and rotation) are -K_e
    m = build_model(_random_design(4))
    assert_allclose(m.K_e, -m.K[6:12], atol=1e-9 * np.abs(m.K).max())
    assert_allclose(m.C_e, -m.C[6:12], atol=1e-9 * np.abs(m.C).max())


def test_zero_arrays_and_many_modes_are_allowed():
    d = paper_design().replace(arrays=())
    assert build_model(d).dof == 12
    a = dataclasses.replace(paper_design().arrays[0], frequencies_hz=np.array([1.0, 2.0, 3.0, 5.0, 8.0]),
                            damping_ratio=np.full(5, 0.01), mode_kinds=("bending", "torsion", "bending", "bending", "torsion"))
    assert build_model(paper_design().replace(arrays=(a,))).dof == 17


def test_momentum_conservation_under_free_vibration():
    # With no external input the linear momentum of the whole system, sum of M rows of the
    # translational rigid modes times x', is conserved: Phi_r^T M x' is constant.
    from scipy.linalg import expm

    m = build_model(_random_design(5))
    A, _, _, _ = m.state_space()
    rng = np.random.default_rng(5)
    X0 = rng.normal(size=A.shape[0])
    n = m.dof
    momentum = lambda X: m.rigid_modes.T @ m.M @ X[n:]
    p0 = momentum(X0)
    for t in (0.01, 0.1, 0.5):
        assert_allclose(momentum(expm(A * t) @ X0), p0, rtol=1e-8, atol=1e-8 * np.abs(p0).max())


def test_parallel_axis_inertia_against_point_masses():
    # a cloud of point masses: the inertia about the origin summed directly equals the inertia
    # about the mass centre shifted by the parallel-axis theorem; stacks broadcast
    from vipopt.structure import parallel_axis_inertia

    rng = np.random.default_rng(7)
    m = rng.uniform(0.5, 2.0, 40)
    r = rng.normal(size=(40, 3)) + [0.3, -0.1, 0.7]

    def inertia(points):
        return sum(mi * (p @ p * np.eye(3) - np.outer(p, p)) for mi, p in zip(m, points))

    c = (m[:, None] * r).sum(axis=0) / m.sum()
    I_cm = inertia(r - c)
    assert_allclose(parallel_axis_inertia(I_cm, m.sum(), c), inertia(r), rtol=1e-13)
    stacked = parallel_axis_inertia(np.stack([I_cm, 2 * I_cm]), m.sum(), c)
    assert_allclose(stacked[1], 2 * I_cm + (inertia(r) - I_cm), rtol=1e-13)


@pytest.mark.parametrize("seed", [None, 3])
def test_rigid_rotation_gain_is_the_inverse_system_inertia(seed):
    # A pure torque spins the free-floating pair about its joint mass centre: theta_b'' = I_sys^-1 T,
    # with I_sys the inertia of payload and bus about their common mass centre (arrays are part of
    # the bus's rigid inertia; their modal coordinates are zero in a rigid-body motion)
    from vipopt.structure import parallel_axis_inertia, parametric_structure, rigid_rotation_gain

    d = paper_design() if seed is None else _random_design(seed)
    p, b = d.payload, d.bus
    r_u = np.asarray(b.base_platform_offset_m, float) + [0.0, 0.0, d.struts.joint_plane_separation_m]
    r_p = r_u + np.asarray(p.mass_centre_offset_m, float)
    r_b = np.asarray(b.mass_centre_offset_m, float)
    r_c = (p.mass_kg * r_p + b.mass_kg * r_b) / (p.mass_kg + b.mass_kg)
    I_sys = (parallel_axis_inertia(p.inertia_kg_m2, p.mass_kg, r_p - r_c)
             + parallel_axis_inertia(b.inertia_kg_m2, b.mass_kg, r_b - r_c))
    assert_allclose(rigid_rotation_gain(build_model(d)), np.linalg.inv(I_sys), rtol=1e-10)
    assert_allclose(rigid_rotation_gain(parametric_structure(d)), np.linalg.inv(I_sys), rtol=1e-10)
