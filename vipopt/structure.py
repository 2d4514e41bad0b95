"""Mass, damping and stiffness matrices of the coupled model (Eqs. 7-12).

Coordinates (Eq. 11)::

    x = [t (3), theta_p (3), b (3), theta_b (3), q_f1 (m_1), ..., q_fJ (m_J)]

t is the displacement of the upper joint-plane centre o_u, b that of the bus body-frame origin
o_b, theta_p and theta_b small rotations, q_fj the mass-normalised modal coordinates of array j.

Strut i joins p_i on the payload to q_i + r_db on the bus. Its elongation is s_i^T G_i x with
G_i = [E_3, -p_i^x, -E_3, (q_i + r_db)^x, 0]; J_i = s_i s_i^T G_i (Eq. 10), so

    K = sum_i k_i G_i^T s_i s_i^T G_i + blkdiag(0, K_f),   C likewise with c_i and C_f,

which is Eq. 11's block rows [J_i; p_i^x J_i; -J_i; -(q_i + r_db)^x J_i]. The wrench reaching the
bus about o_b (Eq. 12) is F_e = K_e x + C_e x', with rows [J_i; (q_i + r_db)^x J_i].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .arrays import body_frame_coupling
from .errors import DesignError
from .geometry import skew, strut_directions

__all__ = ["StructuralModel", "build_model", "check_mass_matrix", "mass_matrix", "strut_basis"]


def _parallel_axis(inertia_cm, mass, offset):
    c = np.asarray(offset, float)
    return np.asarray(inertia_cm, float) + mass * (c @ c * np.eye(3) - np.outer(c, c))


def _mode_counts(design):
    return [a.mode_count for a in design.arrays]


def mass_matrix(design):
    """Mass matrix M of Eq. 11 (SI units), shape (12 + sum m_j, 12 + sum m_j).

    References
    ----------
    Eq. 11 (M_1, M_2) and Eq. 8, seed paper; array coupling per model-notes.md.
    """
    counts = _mode_counts(design)
    n = 12 + sum(counts)
    M = np.zeros((n, n))
    p, b = design.payload, design.bus
    S_p = p.mass_kg * np.asarray(p.mass_centre_offset_m, float)
    S_b = b.mass_kg * np.asarray(b.mass_centre_offset_m, float)
    M[0:3, 0:3] = p.mass_kg * np.eye(3)
    M[0:3, 3:6] = -skew(S_p)
    M[3:6, 0:3] = skew(S_p)
    M[3:6, 3:6] = _parallel_axis(p.inertia_kg_m2, p.mass_kg, p.mass_centre_offset_m)
    M[6:9, 6:9] = b.mass_kg * np.eye(3)
    M[6:9, 9:12] = -skew(S_b)
    M[9:12, 6:9] = skew(S_b)
    M[9:12, 9:12] = _parallel_axis(b.inertia_kg_m2, b.mass_kg, b.mass_centre_offset_m)
    start = 12
    for array, m in zip(design.arrays, counts):
        Pb, Hb = body_frame_coupling(array)
        sl = slice(start, start + m)
        M[6:9, sl] = Pb
        M[sl, 6:9] = Pb.T
        M[9:12, sl] = Hb
        M[sl, 9:12] = Hb.T
        M[sl, sl] = np.eye(m)
        start += m
    return M


def check_mass_matrix(design, source=None):
    """Refuse a design whose mass matrix is not positive definite.

    This happens when the arrays' modal participation exceeds the bus mass or inertia that is
    supposed to contain them.
    """
    M = mass_matrix(design)
    eigs = np.linalg.eigvalsh(M)
    if eigs.min() <= 1e-12 * eigs.max():
        raise DesignError(
            "expected a positive definite mass matrix (array modal momentum within the bus mass "
            f"and inertia), found smallest eigenvalue {eigs.min():.4g}",
            source, "[arrays] / [bus]")


def strut_basis(design):
    """Per-strut unit stiffness matrices G_i^T s_i s_i^T G_i and output rows.

    Returns
    -------
    K_unit : ndarray, shape (N, n, n)
        K = sum_i k_i K_unit[i] + blkdiag(0, K_f) (Eqs. 9-11).
    E_unit : ndarray, shape (N, 6, n)
        K_e = sum_i k_i E_unit[i] (Eq. 12).
    """
    counts = _mode_counts(design)
    n = 12 + sum(counts)
    s = strut_directions(design.struts)
    r_db = np.asarray(design.bus.base_platform_offset_m, float)
    N = design.struts.count
    K_unit = np.zeros((N, n, n))
    E_unit = np.zeros((N, 6, n))
    for i in range(N):
        G = np.zeros((3, n))
        G[:, 0:3] = np.eye(3)
        G[:, 3:6] = -skew(design.struts.upper_joints_m[i])
        G[:, 6:9] = -np.eye(3)
        lever = design.struts.lower_joints_m[i] + r_db
        G[:, 9:12] = skew(lever)
        J = np.outer(s[i], s[i]) @ G  # J_i of Eq. 10
        K_unit[i] = G.T @ np.outer(s[i], s[i]) @ G
        E_unit[i, 0:3] = J
        E_unit[i, 3:6] = skew(lever) @ J
    return K_unit, E_unit


def _array_modal_diagonals(design):
    omega = np.concatenate([2 * np.pi * np.asarray(a.frequencies_hz, float) for a in design.arrays] or [np.zeros(0)])
    zeta = np.concatenate([np.asarray(a.damping_ratio, float) for a in design.arrays] or [np.zeros(0)])
    return omega**2, 2.0 * zeta * omega


def rigid_body_modes(design):
    """The six rigid-body modes of the free-floating structure, shape (n, 6).

    Columns 0-2 translate everything; columns 3-5 rotate everything about o_b. Array modal
    coordinates stay zero because they are measured relative to the bus.
    """
    n = 12 + sum(_mode_counts(design))
    r_u = np.asarray(design.bus.base_platform_offset_m, float) + [0.0, 0.0, design.struts.joint_plane_separation_m]
    Phi = np.zeros((n, 6))
    Phi[0:3, 0:3] = np.eye(3)
    Phi[6:9, 0:3] = np.eye(3)
    Phi[0:3, 3:6] = -skew(r_u)  # t = phi x r_u
    Phi[3:6, 3:6] = np.eye(3)
    Phi[9:12, 3:6] = np.eye(3)
    return Phi


@dataclass(frozen=True)
class StructuralModel:
    """Second-order model M x'' + C x' + K x = U u, F_e = K_e x + C_e x' (Eqs. 11-12).

    Attributes
    ----------
    M, C, K : ndarray, shape (n, n)
    K_e, C_e : ndarray, shape (6, n)
        Output matrices of Eq. 12 (wrench on the bus about o_b).
    U : ndarray, shape (n, 6)
        Input matrix: CMG force and torque (about o_u) on the payload.
    rigid_modes : ndarray, shape (n, 6)
        Null space of K and C.
    flexible_basis : ndarray, shape (n, n - 6)
        Orthonormal basis Q of the M-orthogonal complement of the rigid modes.
    """

    design: object
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    K_e: np.ndarray
    C_e: np.ndarray
    U: np.ndarray
    rigid_modes: np.ndarray
    flexible_basis: np.ndarray

    @property
    def dof(self):
        """Number of degrees of freedom, 12 + 3m for three arrays of m modes."""
        return self.M.shape[0]

    def state_space(self):
        """A, B, C_z, D of Eq. 13 for the full (defective) state X = [x; x']."""
        n = self.dof
        Minv = np.linalg.inv(self.M)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ self.K, -Minv @ self.C]])
        B = np.vstack([np.zeros((n, 6)), Minv @ self.U])
        Cz = np.hstack([self.K_e, self.C_e])
        return A, B, Cz, np.zeros((6, 6))

    def flexible_state_space(self):
        """Minimal realisation without the rigid-body modes, which do not reach F_e.

        Returns
        -------
        A, B, C, D : ndarray
            2(n-6) states; G(s) = C (sI - A)^-1 B equals Eq. 14 exactly.
        """
        Q = self.flexible_basis
        Mf, Cf, Kf = Q.T @ self.M @ Q, Q.T @ self.C @ Q, Q.T @ self.K @ Q
        nf = Q.shape[1]
        Mfi = np.linalg.inv(Mf)
        A = np.block([[np.zeros((nf, nf)), np.eye(nf)], [-Mfi @ Kf, -Mfi @ Cf]])
        B = np.vstack([np.zeros((nf, 6)), Mfi @ Q.T @ self.U])
        C = np.hstack([self.K_e @ Q, self.C_e @ Q])
        return A, B, C, np.zeros((6, 6))


def build_model(design):
    """Assemble the coupled linear model of a design.

    Parameters
    ----------
    design : Design

    Returns
    -------
    StructuralModel

    References
    ----------
    Eqs. 9-12, seed paper; model-notes.md for the block rows and signs.
    """
    M = mass_matrix(design)
    K_unit, E_unit = strut_basis(design)
    k = np.asarray(design.struts.stiffness_n_per_m, float)
    c = np.asarray(design.struts.damping_n_s_per_m, float)
    K = np.tensordot(k, K_unit, axes=1)
    C = np.tensordot(c, K_unit, axes=1)
    Kd, Cd = _array_modal_diagonals(design)
    idx = np.arange(12, M.shape[0])
    K[idx, idx] += Kd
    C[idx, idx] += Cd
    K_e = np.tensordot(k, E_unit, axes=1)
    C_e = np.tensordot(c, E_unit, axes=1)
    U = np.zeros((M.shape[0], 6))
    U[0:6, 0:6] = np.eye(6)
    Phi = rigid_body_modes(design)
    Q = scipy.linalg.null_space((M @ Phi).T)
    return StructuralModel(design, M, C, K, K_e, C_e, U, Phi, Q)
