"""Named coordinate slices (vipopt.layout) against the coordinate vector of Eq. 11."""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from vipopt import layout
from vipopt.design import paper_design
from vipopt.geometry import skew
from vipopt.layout import (BUS, BUS_ROTATION, BUS_TRANSLATION, FORCE, MODES, PAYLOAD, PAYLOAD_ROTATION,
                           PAYLOAD_TRANSLATION, RIGID_DOFS, RIGID_ROTATION, RIGID_TRANSLATION, TORQUE, WRENCH_NAMES,
                           array_modes, dof_count)
from vipopt.structure import build_model


def _indices(*slices, n=RIGID_DOFS):
    return np.concatenate([np.arange(n)[s] for s in slices])


def test_the_four_blocks_partition_the_rigid_dofs_in_the_order_of_eq_11():
    # x = [t, theta_p, b, theta_b, q_f...] (Eq. 11): each 3 long, in this order, no gaps or overlaps
    assert_array_equal(_indices(PAYLOAD_TRANSLATION, PAYLOAD_ROTATION, BUS_TRANSLATION, BUS_ROTATION),
                       np.arange(RIGID_DOFS))
    assert_array_equal(_indices(PAYLOAD, BUS), np.arange(RIGID_DOFS))
    assert_array_equal(_indices(PAYLOAD), _indices(PAYLOAD_TRANSLATION, PAYLOAD_ROTATION))
    assert_array_equal(_indices(BUS), _indices(BUS_TRANSLATION, BUS_ROTATION))
    assert np.arange(RIGID_DOFS + 4)[MODES].tolist() == list(range(RIGID_DOFS, RIGID_DOFS + 4))


def test_wrench_and_rigid_mode_columns_partition_six():
    assert_array_equal(_indices(FORCE, TORQUE, n=6), np.arange(6))
    assert_array_equal(_indices(RIGID_TRANSLATION, RIGID_ROTATION, n=6), np.arange(6))
    assert WRENCH_NAMES[FORCE] == ("force_x_n", "force_y_n", "force_z_n")
    assert WRENCH_NAMES[TORQUE] == ("torque_x_n_m", "torque_y_n_m", "torque_z_n_m")


@pytest.mark.parametrize("counts", [(3, 3, 3), (2, 5), (4,), ()])
def test_array_modes_partition_the_modal_coordinates(counts):
    n = dof_count(counts)
    assert n == 12 + sum(counts)
    got = _indices(*[array_modes(j, counts) for j in range(len(counts))], n=n) if counts else np.zeros(0, int)
    assert_array_equal(got, np.arange(n)[MODES])
    with pytest.raises(IndexError, match="array index j"):
        array_modes(len(counts), counts)


def test_all_names_are_exported():
    assert set(layout.__all__) == {k for k in vars(layout) if not k.startswith("_")}


def test_mass_matrix_blocks_at_the_named_slices():
    # Eqs. 7-8 through the slices: point masses, static moments S = m c, and the bus inertia about
    # o_b by the parallel-axis theorem, I_cm + m (|c|^2 E - c c^T), written out here term by term
    d = paper_design()
    b, p = d.bus, d.payload
    c = np.array([0.03, -0.02, 0.05])
    d = d.replace(bus=dataclasses.replace(b, mass_centre_offset_m=c))
    M = build_model(d).M
    I_cm = np.asarray(b.inertia_kg_m2, float)
    shifted = I_cm + b.mass_kg * np.array([[c[1]**2 + c[2]**2, -c[0] * c[1], -c[0] * c[2]],
                                           [-c[0] * c[1], c[0]**2 + c[2]**2, -c[1] * c[2]],
                                           [-c[0] * c[2], -c[1] * c[2], c[0]**2 + c[1]**2]])
    assert_allclose(M[BUS_ROTATION, BUS_ROTATION], shifted, rtol=1e-14)
    assert_allclose(M[BUS_TRANSLATION, BUS_TRANSLATION], b.mass_kg * np.eye(3), rtol=1e-15)
    assert_allclose(M[BUS_TRANSLATION, BUS_ROTATION], -skew(b.mass_kg * c), rtol=1e-15)
    assert_allclose(M[PAYLOAD_TRANSLATION, PAYLOAD_TRANSLATION], p.mass_kg * np.eye(3), rtol=1e-15)
    # no inertial coupling between payload and bus: they meet only through the struts
    assert np.all(M[PAYLOAD, BUS] == 0.0)
    # mass-normalised modes of each array, coupled to the bus only
    counts = [a.mode_count for a in d.arrays]
    for j in range(len(counts)):
        q = array_modes(j, counts)
        assert_array_equal(M[q, q], np.eye(counts[j]))
        assert np.all(M[q, PAYLOAD] == 0.0)
        assert np.abs(M[q, BUS]).max() > 0.0


def test_rigid_mode_columns_move_the_coordinates_they_name():
    d = paper_design()
    m = build_model(d)
    Phi = m.rigid_modes
    r_u = np.asarray(d.bus.base_platform_offset_m, float) + [0.0, 0.0, d.struts.joint_plane_separation_m]
    T, R = Phi[:, RIGID_TRANSLATION], Phi[:, RIGID_ROTATION]
    # a translation moves both bodies alike and rotates nothing
    assert_array_equal(T[PAYLOAD_TRANSLATION], np.eye(3))
    assert_array_equal(T[BUS_TRANSLATION], np.eye(3))
    assert np.all(T[PAYLOAD_ROTATION] == 0.0) and np.all(T[BUS_ROTATION] == 0.0) and np.all(T[MODES] == 0.0)
    # a rotation phi about o_b: both bodies turn by phi, o_b stays, o_u moves by phi x r_u
    phi = np.array([0.3, -0.2, 0.5])
    x = R @ phi
    assert_array_equal(x[PAYLOAD_ROTATION], phi)
    assert_array_equal(x[BUS_ROTATION], phi)
    assert np.all(x[BUS_TRANSLATION] == 0.0) and np.all(x[MODES] == 0.0)
    assert_allclose(x[PAYLOAD_TRANSLATION], np.cross(phi, r_u), rtol=1e-15)
    # neither deforms a strut nor loads the bus (Eqs. 11-12)
    assert np.abs(m.K @ Phi).max() < 1e-10 * np.abs(m.K).max()
    assert np.abs(m.K_e @ Phi).max() < 1e-10 * np.abs(m.K_e).max()
    # the translational modes carry the whole mass
    assert_allclose(T.T @ m.M @ T, (d.payload.mass_kg + d.bus.mass_kg) * np.eye(3), rtol=1e-14)


def test_the_cmg_wrench_enters_the_payload_rows():
    m = build_model(paper_design())
    assert_array_equal(m.U[PAYLOAD_TRANSLATION, FORCE], np.eye(3))
    assert_array_equal(m.U[PAYLOAD_ROTATION, TORQUE], np.eye(3))
    U = m.U.copy()
    U[PAYLOAD_TRANSLATION, FORCE] = 0.0
    U[PAYLOAD_ROTATION, TORQUE] = 0.0
    assert np.all(U == 0.0)
