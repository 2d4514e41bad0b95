"""CMG cluster: pyramid geometry, rotor imbalance disturbances (Eqs. 5-6) and steering.

Four single-gimbal CMGs sit in a pyramid on the payload. CMG i (azimuth a_i = 0, 90, 180,
270 deg) has the gimbal axis g_i tilted by the skew angle beta from the payload z axis towards
its face, and at gimbal angle delta_i the spin axis

    s_i(delta_i) = cos(delta_i) s0_i + sin(delta_i) (g_i x s0_i),   s0_i = (-sin a_i, cos a_i, 0),

which is Wie's pyramid (Space Vehicle Dynamics and Control, 2nd ed., 2008, Sect. 7.3). The
cluster momentum is H = sum_i h_i s_i and its Jacobian has the columns h_i g_i x s_i::

             z (platform)
             |   g_i (gimbal axis, beta from z)
             |  /
             | /  s_i (spin axis, normal to g_i)
     o_u ----+-------------- joint plane
              r_fu,i: rotor centre from o_u

Rotor disturbances (Eqs. 5-6 of the seed paper), in the payload frame, for rotor frame
A_uw = [g, s x g, s] R_z(phi) spinning at Omega about s (phi = phi_0 + Omega t):

    F_d = -m_w A_uw Omega^x Omega^x rho_w
    T_d = r_fu^x F_d + A_uw [I_w Omega^x + (I_w Omega^x)^T] Omega = r_fu^x F_d - A_uw Omega x (I_w Omega)

with I_w = A_w1 diag(I_t, I_t, I_s) A_w1^T + m_w (rho^T rho E - rho rho^T) about the rotor's
geometric centre. Both are a wrench of fixed pattern rotating at Omega, so for frozen gimbal
angles the cluster wrench is exactly Re(D e^{i Omega t}) with a complex 6-vector D
(:func:`imbalance_phasors`); :func:`imbalance_wrench` evaluates Eqs. 5-6 literally and the
tests check the two against each other. Harmonic k (``harmonic_numbers``) is the same
pattern at rotor angle h_k phi, scaled by ``harmonic_amplitude_ratios`` (an empirical extension
in the manner of Masterson, Miller and Grogan, J. Sound Vib. 249(3), 2002; Eqs. 5-6 alone give
h = 1).

Steering: the singularity-robust inverse (Nakamura and Hanafusa, 1986; Bedrossian, Paradiso,
Bergmann and Rowell, JGCD 13(6), 1990; Wie 2008, Sect. 7.3)

    delta' = A^T (A A^T + lambda E)^-1 H'_cmd / h,   lambda = lambda_0 exp(-mu det(A A^T)),

with A the Jacobian for unit rotor momentum, followed by the gimbal-rate limit (the whole vector
is scaled down, so the torque direction is kept). The torque on the payload is -H'.
"""

from __future__ import annotations

import math

import numpy as np

from .layout import FORCE, TORQUE

__all__ = ["PhasorPattern", "gimbal_axes", "spin_axes", "jacobian", "cluster_momentum", "rotor_inertia_about_centre",
           "imbalance_wrench", "imbalance_phasors", "steering_rates", "STEERING_LAWS"]

STEERING_LAWS = ("singularity_robust", "pseudo_inverse")
_AZIMUTHS_RAD = np.radians([0.0, 90.0, 180.0, 270.0])


def gimbal_axes(cluster):
    """Unit gimbal axes g_i in the payload frame, shape (4, 3)."""
    b = math.radians(cluster.skew_angle_deg)
    a = _AZIMUTHS_RAD
    return np.stack([math.sin(b) * np.cos(a), math.sin(b) * np.sin(a), np.full(4, math.cos(b))], axis=1)


def _spin_basis(cluster):
    g = gimbal_axes(cluster)
    s0 = np.stack([-np.sin(_AZIMUTHS_RAD), np.cos(_AZIMUTHS_RAD), np.zeros(4)], axis=1)
    return g, s0, np.cross(g, s0)


def spin_axes(cluster, gimbal_angles_rad):
    """Unit spin axes s_i(delta_i), shape (..., 4, 3)."""
    _, s0, t0 = _spin_basis(cluster)
    d = np.asarray(gimbal_angles_rad, float)[..., None]
    return np.cos(d) * s0 + np.sin(d) * t0


def jacobian(cluster, gimbal_angles_rad):
    """dH/d(delta) for unit rotor momentum, columns g_i x s_i, shape (3, 4)."""
    g = gimbal_axes(cluster)
    return np.cross(g, spin_axes(cluster, gimbal_angles_rad)).T


def cluster_momentum(cluster, gimbal_angles_rad):
    """H = sum_i h_i s_i(delta_i) (N m s), shape (..., 3)."""
    s = spin_axes(cluster, gimbal_angles_rad)
    return np.einsum("i,...ij->...j", cluster.rotor_momentum_n_m_s, s)


def _small_rotation(v):
    """Rotation matrix of rotation vector v (Rodrigues)."""
    v = np.asarray(v, float)
    a = float(np.linalg.norm(v))
    if a == 0.0:
        return np.eye(3)
    k = v / a
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * K @ K


def rotor_inertia_about_centre(cluster):
    """I_w^{o_f} of Eq. 6 in each rotor frame (kg m^2), shape (4, 3, 3).

    A_w1 diag(I_t, I_t, I_s) A_w1^T + m_w (rho^T rho E - rho rho^T): the principal axis tilted
    by the misalignment, moved from the mass centre to the geometric centre.
    """
    out = np.zeros((4, 3, 3))
    for i in range(4):
        A = _small_rotation(cluster.principal_axis_misalignment_rad[i])
        It, Is = cluster.rotor_transverse_inertia_kg_m2[i], cluster.rotor_spin_inertia_kg_m2[i]
        rho = cluster.rotor_mass_centre_offset_m[i]
        out[i] = A @ np.diag([It, It, Is]) @ A.T + cluster.rotor_mass_kg[i] * (rho @ rho * np.eye(3) - np.outer(rho, rho))
    return out


def imbalance_wrench(cluster, gimbal_angles_rad, time_s):
    """Cluster disturbance wrench [F_d; T_d] about o_u, Eqs. 5-6 evaluated literally.

    Parameters
    ----------
    cluster : CmgCluster
    gimbal_angles_rad : array_like, shape (4,)
        Gimbal angles, held fixed.
    time_s : array_like, shape (N,)
        Times (s); rotor i is at angle phi_0,i + Omega t.

    Returns
    -------
    ndarray, shape (N, 6)
        Force (N) and torque about o_u (N m) on the payload, payload frame, all harmonics.

    References
    ----------
    Eqs. 5-6, seed paper.
    """
    t = np.atleast_1d(np.asarray(time_s, float))
    g = gimbal_axes(cluster)
    s = spin_axes(cluster, gimbal_angles_rad)
    W = cluster.rotor_speed_rad_s
    I_w = rotor_inertia_about_centre(cluster)
    Om = np.array([0.0, 0.0, W])
    Ox = np.array([[0.0, -W, 0.0], [W, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out = np.zeros((len(t), 6))
    for i in range(4):
        R0 = np.stack([g[i], np.cross(s[i], g[i]), s[i]], axis=1)
        m, rho, r = cluster.rotor_mass_kg[i], cluster.rotor_mass_centre_offset_m[i], cluster.positions_m[i]
        for hk, ak in zip(cluster.harmonic_numbers, cluster.harmonic_amplitude_ratios):
            phi = hk * (math.radians(cluster.rotor_phase_deg[i]) + W * t)
            c, sn = np.cos(phi), np.sin(phi)
            Rz = np.zeros((len(t), 3, 3))
            Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -sn, sn, c, 1.0
            A_uw = R0 @ Rz
            F = -m * A_uw @ (Ox @ Ox @ rho)                                       # Eq. 5
            T_rot = A_uw @ ((I_w[i] @ Ox + (I_w[i] @ Ox).T) @ Om)                 # Eq. 6, second term
            out[:, FORCE] += ak * F
            out[:, TORQUE] += ak * (np.cross(r, F) + T_rot)
    return out


class PhasorPattern:
    """Constant per-rotor factors of the disturbance phasors (depend only on the cluster)."""

    def __init__(self, cluster):
        self.cluster = cluster
        W = cluster.rotor_speed_rad_s
        I_w = rotor_inertia_about_centre(cluster)
        rho = cluster.rotor_mass_centre_offset_m
        h = np.asarray(cluster.harmonic_numbers, float)[:, None]
        a = np.asarray(cluster.harmonic_amplitude_ratios, float)[:, None]
        phase = np.exp(1j * h * np.radians(cluster.rotor_phase_deg)[None, :])  # (H, 4)
        self.c_force = a * phase * (cluster.rotor_mass_kg * W**2 * (rho[:, 0] + 1j * rho[:, 1]))[None, :]
        self.c_torque = a * phase * (W**2 * (I_w[:, 1, 2] - 1j * I_w[:, 0, 2]))[None, :]
        self.g, self.s0, self.t0 = _spin_basis(cluster)
        self.r = np.asarray(cluster.positions_m, float)

    def phasors(self, gimbal_angles_rad):
        d = np.asarray(gimbal_angles_rad, float)[:, None]
        s = np.cos(d) * self.s0 + np.sin(d) * self.t0
        w = self.g - 1j * np.cross(s, self.g)                     # R0 [1, -i, 0]
        F = self.c_force[:, :, None] * w[None]                    # (H, 4, 3)
        T = np.cross(self.r[None], F) + self.c_torque[:, :, None] * w[None]
        return np.concatenate([F.sum(axis=1), T.sum(axis=1)], axis=1)


def imbalance_phasors(cluster, gimbal_angles_rad):
    """Complex amplitudes D_k of the cluster wrench, one row per harmonic, shape (H, 6).

    The wrench of Eqs. 5-6 with the gimbals held at ``gimbal_angles_rad`` is
    ``Re(sum_k D_k exp(i h_k Omega t))``: force (N), then torque about o_u (N m), payload frame.

    References
    ----------
    Eqs. 5-6, seed paper; the derivation is in the module docstring.
    """
    return PhasorPattern(cluster).phasors(gimbal_angles_rad)


def steering_rates(cluster, gimbal_angles_rad, momentum_rate_cmd_n_m):
    """Gimbal rates for a commanded momentum rate H'_cmd (SR inverse and rate limit).

    Parameters
    ----------
    cluster : CmgCluster
    gimbal_angles_rad : ndarray, shape (4,)
    momentum_rate_cmd_n_m : ndarray, shape (3,)
        Commanded H' (N m); the torque on the payload is -H'.

    Returns
    -------
    rates_rad_s : ndarray, shape (4,)
    singularity_measure : float
        det(A A^T) for unit rotor momentum (0 at a singularity; 16 cos^4 b sin^2 b at delta = 0).
    limited : bool
        True when the gimbal-rate limit scaled the command down.

    References
    ----------
    Wie, Space Vehicle Dynamics and Control, 2nd ed., 2008, Sect. 7.3 (SR inverse);
    Bedrossian et al., JGCD 13(6), 1990.
    """
    h = cluster.rotor_momentum_n_m_s
    h_ref = float(np.mean(h))
    A = jacobian(cluster, gimbal_angles_rad) * (h / h_ref)[None, :]
    AAt = A @ A.T
    m = float(np.linalg.det(AAt))
    lam = 0.0
    if cluster.steering_law == "singularity_robust":
        lam = cluster.singularity_robust_gain * math.exp(-cluster.singularity_robust_decay * m)
    elif cluster.steering_law != "pseudo_inverse":
        raise ValueError(f"steering_law: expected one of {STEERING_LAWS}, found {cluster.steering_law!r}")
    rates = A.T @ np.linalg.solve(AAt + lam * np.eye(3), np.asarray(momentum_rate_cmd_n_m, float) / h_ref)
    peak = float(np.max(np.abs(rates)))
    limited = peak > cluster.max_gimbal_rate_rad_s
    if limited:
        rates = rates * (cluster.max_gimbal_rate_rad_s / peak)
    return rates, m, limited
