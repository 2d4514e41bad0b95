"""Independent cross-implementation of the linear VIP model, used only as a test oracle.

Written without reading vipopt's own model code (``structure``, ``statespace``, ``arrays``,
``geometry``); it takes nothing from vipopt but the input values of a :class:`vipopt.design.Design`.
It builds the model a different way from the paper's closed-form blocks (Eqs. 7-12, seed paper):

- the mass matrix comes from the kinetic energy: each rigid body's mass-centre velocity and
  angular velocity written as linear maps of x', and each panel discretised into Gauss-quadrature
  point masses whose absolute velocity (rigid bus motion plus A^T phi q') is summed as m v^T v;
- the strut elongation rows come from finite differences of the exact nonlinear strut lengths
  |P_i(x) - Q_i(x)|, with the rotations applied as exact rotation matrices;
- the cantilever modes come from the roots of cos(b) cosh(b) = -1, normalised numerically;
- the transmissibility comes from a direct solve of (-w^2 M + j w C + K) X = B at each frequency.

Three-parameter (Zener, relaxation) struts: a spring k_s,i in series with the damper c_i, both in
parallel with the spring k_i. With the elongation e_i and the damper's elongation delta_i (a
massless internal node), the tension is f_i = k_i e_i + k_s,i (e_i - delta_i) with
c_i delta_i' = k_s,i (e_i - delta_i). The direct solve eliminates delta_i: each strut has the
complex stiffness z_i(j w) = k_i + j w c_i / (1 + j w c_i / k_s,i) = k_i + k_s,i c_i j w /
(k_s,i + c_i j w), which is k_i + j w c_i exactly when k_s,i = inf (two-parameter strut).
:func:`state_space` keeps delta_i as a state instead (an explicit first-order realisation that
does not use z_i), so the two forms check each other.

Sketch (body frame, z up)::

          o_u + p_i  ____payload____   t, th_p
                     \\  /\\  /\\  /      six axial struts: k_i beside (c_i in series with k_s,i)
          o_b + r_db + q_i ~~base~~
                      [   bus   ]==== panel (array frame: span along y, normal along x)
                        o_b           b, th_b; q_f relative to the bus (hybrid coordinates)

Coordinates x = [t (3), th_p (3), b (3), th_b (3), q_f (array by array)].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

__all__ = [
    "OracleModel",
    "beam_root",
    "beam_shape",
    "oracle_model",
    "rigid_motion_basis",
    "state_space",
    "state_space_transmissibility",
    "strut_complex_stiffness",
    "transmissibility",
    "natural_frequencies_hz",
]

RIGID_DOF = 12


def _skew(v):
    """Cross-product matrix: _skew(a) @ b == np.cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ----------------------------------------------------------------------------------------------
# Cantilever beam and St Venant torsion mode shapes
# ----------------------------------------------------------------------------------------------

def beam_root(n):
    """n-th root (n = 1, 2, ...) of cos(b) cosh(b) = -1, the clamped-free beam eigenvalue."""
    f = lambda b: np.cos(b) + 1.0 / np.cosh(b)  # same roots, bounded
    lo = max((n - 1) * np.pi, 1e-9)
    return brentq(f, lo, n * np.pi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)


def beam_shape(n, xi):
    """Un-normalised n-th clamped-free Euler-Bernoulli mode at xi = y / L (tip value > 0 for n odd).

    psi = cosh(b xi) - cos(b xi) - sigma (sinh(b xi) - sin(b xi)), sigma = (cosh b + cos b) /
    (sinh b + sin b), with cosh - sigma sinh evaluated without cancellation.
    """
    b = beam_root(n)
    xi = np.asarray(xi, float)
    den = np.sinh(b) + np.sin(b)
    one_minus_sigma = (np.sin(b) - np.cos(b) - np.exp(-b)) / den
    sigma = 1.0 - one_minus_sigma
    u = b * xi
    hyper = 0.5 * np.exp(u) * one_minus_sigma + 0.5 * np.exp(-u) * (1.0 + sigma)
    return hyper - np.cos(u) + sigma * np.sin(u)


def _torsion_shape(n, xi):
    return np.sin((2 * n - 1) * np.pi * np.asarray(xi, float) / 2.0)


# ----------------------------------------------------------------------------------------------
# Panels as point masses
# ----------------------------------------------------------------------------------------------

def _panel_points(array, n_span, n_width):
    """Gauss-Legendre point masses over the panel: array-frame positions (N, 3), masses (N,), and
    the out-of-plane (array x) displacement of each mass-normalised mode at each point (N, m)."""
    L, W = float(array.span_m), float(array.width_m)
    gy, wy = np.polynomial.legendre.leggauss(n_span)
    gz, wz = np.polynomial.legendre.leggauss(n_width)
    y = 0.5 * L * (gy + 1.0)
    z = 0.5 * W * gz
    Y, Z = np.meshgrid(y, z, indexing="ij")
    area_w = np.outer(0.5 * L * wy, 0.5 * W * wz)  # sums to L * W
    dm = (array.mass_kg / (L * W)) * area_w.ravel()
    pos = np.column_stack([np.zeros(Y.size), Y.ravel(), Z.ravel()])

    kinds = array.mode_kinds
    if kinds is None:
        raise ValueError("the oracle only handles arrays given by mode_kinds")
    if len(kinds) != len(array.frequencies_hz):
        raise ValueError(f"expected one mode kind per frequency ({len(array.frequencies_hz)}), "
                         f"found {len(kinds)}")
    shapes = []
    count = {"bending": 0, "torsion": 0}
    for kind in kinds:
        count[kind] += 1
        n = count[kind]
        xi = pos[:, 1] / L
        if kind == "bending":
            raw = beam_shape(n, xi)
        elif kind == "torsion":
            raw = pos[:, 2] * _torsion_shape(n, xi)  # displacement along x = z * theta
        else:
            raise ValueError(f"unknown mode kind {kind!r}")
        shapes.append(raw / np.sqrt(np.sum(dm * raw**2)))  # int phi^2 dm = 1
    return pos, dm, np.column_stack(shapes) if shapes else np.zeros((len(dm), 0))


# ----------------------------------------------------------------------------------------------
# Model
# ----------------------------------------------------------------------------------------------

@dataclass
class OracleModel:
    """Second-order model M x'' + C x' + K x = B u, output y = W diag(k + c d/dt) J x.

    With three-parameter struts (finite ``ks``), C and K still hold the struts as if they were
    two-parameter (k_i and c_i in parallel); :func:`transmissibility` replaces each strut's
    k_i + j w c_i by z_i(j w), and :func:`state_space` uses ``K_arrays`` and ``C_arrays``.

    Attributes
    ----------
    M, C, K : ndarray, shape (n, n)
    B : ndarray, shape (n, 6)
        Input map for u = [F at o_u (N); torque on the payload (N m)].
    J : ndarray, shape (N, n)
        Linearised strut elongation rows (d = J x).
    W : ndarray, shape (6, N)
        Unit wrench on the bus per unit strut tension: [s_i; (r_db + q_i) x s_i].
    k, c : ndarray, shape (N,)
        Strut stiffness (N/m) and damping (N s/m).
    ks : ndarray, shape (N,)
        Series stiffness k_s,i of each strut's damper (N/m); inf for a two-parameter strut.
    C_arrays, K_arrays : ndarray, shape (n, n)
        The arrays' modal damping and stiffness alone (no strut terms).
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    B: np.ndarray
    J: np.ndarray
    W: np.ndarray
    k: np.ndarray
    c: np.ndarray
    ks: np.ndarray = None
    C_arrays: np.ndarray = None
    K_arrays: np.ndarray = None

    def __post_init__(self):
        if self.ks is None:
            self.ks = np.full(len(self.k), np.inf)


def _rigid_body_mass(mass, inertia_cm, cm_offset):
    """6x6 mass matrix of a rigid body in [translation of reference point, rotation] coordinates.

    T = 1/2 m |v_cm|^2 + 1/2 w^T I_cm w with v_cm = v_ref + w x c = [E, -c^x] [v_ref; w].
    """
    Lv = np.hstack([np.eye(3), -_skew(np.asarray(cm_offset, float))])
    Lw = np.hstack([np.zeros((3, 3)), np.eye(3)])
    return mass * Lv.T @ Lv + Lw.T @ np.asarray(inertia_cm, float) @ Lw


def _strut_lengths(design, x12):
    """Exact strut lengths |P_i - Q_i| for rigid-body coordinates x12 (the arrays do not move
    the joints)."""
    s = design.struts
    r_db = np.asarray(design.bus.base_platform_offset_m, float)
    r_u = r_db + np.array([0.0, 0.0, float(s.joint_plane_separation_m)])
    t, th_p, b, th_b = x12[0:3], x12[3:6], x12[6:9], x12[9:12]
    Rp = Rotation.from_rotvec(th_p).as_matrix()
    Rb = Rotation.from_rotvec(th_b).as_matrix()
    P = r_u + t + np.asarray(s.upper_joints_m, float) @ Rp.T
    Q = b + (r_db + np.asarray(s.lower_joints_m, float)) @ Rb.T
    return np.linalg.norm(P - Q, axis=1)


def _elongation_rows(design, step=1e-4):
    """d l_i / d x12 at x = 0 by a fourth-order central difference of the exact lengths."""
    n_struts = design.struts.count
    J = np.zeros((n_struts, RIGID_DOF))
    for j in range(RIGID_DOF):
        e = np.zeros(RIGID_DOF)
        e[j] = step
        J[:, j] = (-_strut_lengths(design, 2 * e) + 8 * _strut_lengths(design, e)
                   - 8 * _strut_lengths(design, -e) + _strut_lengths(design, -2 * e)) / (12 * step)
    return J


def rigid_motion_basis(design):
    """Infinitesimal rigid motions of the whole system in the 12 rigid coordinates, shape (12, 6).

    Columns: translation of everything by a vector a, then rotation of everything by phi about
    o_b; the payload reference point o_u = r_db + [0, 0, h] then moves by a + phi x r_u.
    """
    r_u = np.asarray(design.bus.base_platform_offset_m, float) + np.array(
        [0.0, 0.0, float(design.struts.joint_plane_separation_m)])
    T = np.zeros((RIGID_DOF, 6))
    T[0:3, 0:3], T[0:3, 3:6] = np.eye(3), -_skew(r_u)
    T[3:6, 3:6] = np.eye(3)
    T[6:12, :] = np.eye(6)
    return T


def _rigid_complement_projector(design):
    """Orthogonal projector onto the complement of the rigid motions.

    A rigid motion of the whole system leaves every exact strut length unchanged, so the exact
    gradient rows satisfy J T = 0. Finite differences meet this only to round-off (about 1e-12),
    which the large rigid-body response of a free-floating system (about 1 / (w^2 m)) amplifies at
    very low frequency. Projecting removes just that round-off. (The direct solve itself still
    loses about eps k / (w^2 m) relative accuracy there: about 1e-14 at 0.3 Hz, 1e-9 at 0.003 Hz.)
    """
    T = rigid_motion_basis(design)
    return np.eye(RIGID_DOF) - T @ np.linalg.solve(T.T @ T, T.T)


def _series_stiffness(design, count):
    """k_s,i from the design: its series stiffness for three-parameter struts, else inf."""
    s = design.struts
    model = getattr(s, "model", "two_parameter")
    if model == "two_parameter":
        return np.full(count, np.inf)
    if model != "three_parameter":
        raise ValueError(f"unknown strut model {model!r}")
    return np.broadcast_to(np.asarray(s.series_stiffness_n_per_m, float), (count,)).copy()


def oracle_model(design, n_span=48, n_width=6, series_stiffness_n_per_m=None):
    """Build the oracle model of a design.

    Parameters
    ----------
    design : vipopt.design.Design
    n_span, n_width : int
        Gauss points per panel along the span and the width.
    series_stiffness_n_per_m : float or array_like, optional
        k_s,i (N/m; inf: a two-parameter strut), in place of what the design says (its
        ``struts.series_stiffness_n_per_m`` for ``struts.model = "three_parameter"``, else inf).
    """
    arrays = tuple(design.arrays)
    n_modes = [len(a.frequencies_hz) for a in arrays]
    n = RIGID_DOF + sum(n_modes)
    M = np.zeros((n, n))
    C = np.zeros((n, n))
    K = np.zeros((n, n))

    p, bus = design.payload, design.bus
    M[0:6, 0:6] = _rigid_body_mass(p.mass_kg, p.inertia_kg_m2, p.mass_centre_offset_m)
    M[6:12, 6:12] = _rigid_body_mass(bus.mass_kg, bus.inertia_kg_m2, bus.mass_centre_offset_m)

    # Panels: the bus data already count the panel mass as rigid, so only the coupling and
    # modal parts of each panel's kinetic energy are added.
    start = RIGID_DOF
    for a, m in zip(arrays, n_modes):
        A = np.asarray(a.rotation, float)
        pos_f, dm, phi = _panel_points(a, n_span, n_width)
        r_body = np.asarray(a.position_m, float) + pos_f @ A  # rows: A^T r_f
        normal_body = A[0, :]  # A^T e_x
        sl = slice(start, start + m)
        for r, w, ph in zip(r_body, dm, phi):
            # velocity of the point: b' - r^x th_b' + normal * (phi . q')
            V = np.zeros((3, n))
            V[:, 6:9] = np.eye(3)
            V[:, 9:12] = -_skew(r)
            V[:, sl] = np.outer(normal_body, ph)
            Mp = w * V.T @ V
            Mp[6:12, 6:12] = 0.0  # rigid panel mass is in the bus data
            M += Mp
        omega = 2 * np.pi * np.asarray(a.frequencies_hz, float)
        zeta = np.broadcast_to(np.asarray(a.damping_ratio, float), omega.shape)
        K[sl, sl] += np.diag(omega**2)
        C[sl, sl] += np.diag(2 * zeta * omega)
        start += m

    K_arrays, C_arrays = K.copy(), C.copy()
    s = design.struts
    k = np.asarray(s.stiffness_n_per_m, float)
    c = np.asarray(s.damping_n_s_per_m, float)
    if series_stiffness_n_per_m is None:
        ks = _series_stiffness(design, len(k))
    else:
        ks = np.broadcast_to(np.asarray(series_stiffness_n_per_m, float), k.shape).copy()
    if not np.all(ks > 0):
        raise ValueError(f"series stiffness must be positive, found {ks}")
    if np.any(np.isfinite(ks) & ~(c > 0)):
        raise ValueError("a three-parameter strut needs c > 0")
    J = np.zeros((s.count, n))
    J[:, :RIGID_DOF] = _elongation_rows(design) @ _rigid_complement_projector(design)
    K += J.T @ (k[:, None] * J)
    C += J.T @ (c[:, None] * J)

    # Output wrench on the bus about o_b from the rest geometry.
    r_db = np.asarray(bus.base_platform_offset_m, float)
    r_u = r_db + np.array([0.0, 0.0, float(s.joint_plane_separation_m)])
    P0 = r_u + np.asarray(s.upper_joints_m, float)
    Q0 = r_db + np.asarray(s.lower_joints_m, float)
    S = (P0 - Q0) / np.linalg.norm(P0 - Q0, axis=1)[:, None]  # bus -> payload
    W = np.vstack([S.T, np.cross(Q0, S).T])

    B = np.zeros((n, 6))
    B[0:6, 0:6] = np.eye(6)
    return OracleModel(M=M, C=C, K=K, B=B, J=J, W=W, k=k, c=c, ks=ks, C_arrays=C_arrays, K_arrays=K_arrays)


def strut_complex_stiffness(k, c, ks, omega_rad_s):
    """z(j w) = k + k_s c j w / (k_s + c j w) (N/m), written k + j w c / (1 + j w c / k_s).

    The second form is exactly k + j w c for k_s = inf (j w c / inf = 0), with no special case.
    """
    jwc = 1j * omega_rad_s * np.asarray(c, float)
    return np.asarray(k, float) + jwc / (1.0 + jwc / np.asarray(ks, float))


def transmissibility(model, freq_hz):
    """G(j w) = F_e / u by direct solves, shape (n_freq, 6, 6), rows outputs, columns inputs.

    Each strut enters through its complex stiffness z_i(j w) (:func:`strut_complex_stiffness`):
    (-w^2 M + j w C + K + J^T diag(z - k - j w c) J) X = B, tension z_i (J X)_i. For
    two-parameter struts z - k - j w c is exactly zero, so the solve is the two-parameter one.
    """
    freq_hz = np.atleast_1d(np.asarray(freq_hz, float))
    out = np.empty((len(freq_hz), 6, 6), complex)
    for i, f in enumerate(freq_hz):
        w = 2 * np.pi * f
        z = strut_complex_stiffness(model.k, model.c, model.ks, w)
        Z = -w**2 * model.M + 1j * w * model.C + model.K
        extra = z - (model.k + 1j * w * model.c)
        if np.any(extra != 0):
            Z = Z + model.J.T @ (extra[:, None] * model.J)
        X = np.linalg.solve(Z, model.B)
        tension = z[:, None] * (model.J @ X)
        out[i] = model.W @ tension
    return out


def state_space(model):
    """First-order realisation (A, B, C, D) with each damper's elongation delta_i as a state.

    States [x (n), v = x' (n), delta_i (one per strut of finite k_s,i)]; it does not use z(s):

        x' = v
        M v' = B u - K_arrays x - C_arrays v - J^T f
        c_i delta_i' = k_s,i (e_i - delta_i),     e = J x
        f_i = k_i e_i + k_s,i (e_i - delta_i)      (finite k_s,i)
        f_i = k_i e_i + c_i e_i'                   (k_s,i = inf: two-parameter strut)
        y = W f

    Returns
    -------
    A, B, C, D : ndarray
        Shapes (2n + d, 2n + d), (2n + d, 6), (6, 2n + d), (6, 6).
    """
    M, J = model.M, model.J
    n = M.shape[0]
    finite = np.isfinite(model.ks)
    nd = int(finite.sum())
    ks = np.where(finite, model.ks, 0.0)
    cv = np.where(finite, 0.0, model.c)  # dashpot on the elongation rate: two-parameter struts only
    Fx = (model.k + ks)[:, None] * J  # f = Fx x + Fv v + Fd delta
    Fv = cv[:, None] * J
    Fd = np.zeros((len(model.k), nd))
    Fd[np.flatnonzero(finite), np.arange(nd)] = -model.ks[finite]
    Minv = np.linalg.inv(M)
    A = np.zeros((2 * n + nd, 2 * n + nd))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -Minv @ (model.K_arrays + J.T @ Fx)
    A[n:2 * n, n:2 * n] = -Minv @ (model.C_arrays + J.T @ Fv)
    A[n:2 * n, 2 * n:] = -Minv @ (J.T @ Fd)
    rate = model.ks[finite] / model.c[finite]  # k_s / c (1/s)
    A[2 * n:, :n] = rate[:, None] * J[finite]
    A[2 * n:, 2 * n:] = -np.diag(rate)
    B = np.zeros((2 * n + nd, model.B.shape[1]))
    B[n:2 * n] = Minv @ model.B
    C = model.W @ np.hstack([Fx, Fv, Fd])
    D = np.zeros((C.shape[0], B.shape[1]))
    return A, B, C, D


def state_space_transmissibility(model, freq_hz):
    """G(j w) = C (j w I - A)^-1 B + D from :func:`state_space`, shape (n_freq, 6, 6)."""
    A, B, C, D = state_space(model)
    freq_hz = np.atleast_1d(np.asarray(freq_hz, float))
    out = np.empty((len(freq_hz), C.shape[0], B.shape[1]), complex)
    eye = np.eye(A.shape[0])
    for i, f in enumerate(freq_hz):
        out[i] = C @ np.linalg.solve(2j * np.pi * f * eye - A, B) + D
    return out


def natural_frequencies_hz(M, K, n_rigid=6):
    """Undamped natural frequencies (Hz), the rigid-body modes dropped, ascending."""
    from scipy.linalg import eigh

    lam = eigh(K, M, eigvals_only=True)
    lam = np.sort(lam)
    return np.sqrt(np.clip(lam[n_rigid:], 0.0, None)) / (2 * np.pi), lam[:n_rigid]
