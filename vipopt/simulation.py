"""Time-domain attitude simulation with CMG imbalance disturbances (Sect. 4, Figs. 7-8).

Model
-----
The structure is the coupled linear model of Eqs. 7-12 (payload, struts, bus, arrays), with
the payload either on the VIP (``mounting="vip"``) or rigidly attached (``mounting="rigid"``:
payload and bus one rigid body plus the arrays, the Galerkin reduction x = T x_r of the same
M, C, K onto the constraint t = b + theta_b x r_u, theta_p = theta_b; no large stiffness).
Its inputs are the wrench on the payload about o_u: the CMG torque -H' (steering) and the rotor
imbalance wrench of Eqs. 5-6 (:mod:`vipopt.cmg`)::

    quaternion q --(error 2 sgn(q0) q_v)--> PID --T_c--> SR steering --delta'--> -H' --+
         ^                                                                            |
         | rotation-vector update from the gyro's angle increment                     v
    bus rate <-------------- linear structure (VIP or rigid) <---- imbalance Re(D e^{i h Omega t})

The bus attitude for the controller is a unit quaternion propagated from the bus body rate
(nonlinear kinematics, q_{k+1} = q_k (x) exp(dtheta / 2)); the linear coordinates theta_b only
supply the rate and its integral, which they carry exactly. The controller is the design's
``[controller]``, sampled at the control step T exactly as :mod:`vipopt.control_law` defines the
sampled law: the rate measured as the angle increment over the last control step over its length
(a rate-integrating gyro), the optional derivative filter discretised for a rate held over the
step, the integral a forward sum::

    w_m,k = (theta_k - theta_{k-1}) / T,    w_f,k = a w_f,k-1 + (1 - a) w_m,k,   a = exp(-T / tau),
    I_k = I_{k-1} + T e_{k-1},              T_c,k = -(K_p e_k + K_i I_k + K_d w_f,k),

(a = 0 without a filter). The command of sample k is applied ``control_delay_periods`` = m
steps later: the steering law is given T_c,k-m at the gimbal angles of step k (zero before the
first m commands exist), so that the torque the CMGs apply over [kT, (k+1)T) is the delayed
command, not a delayed gimbal rate computed for other gimbal angles. With ``control_period_s``
set, the control step is that period; for a continuous design the simulation samples the same
law at its own control step (``control_step_s``, 5 ms by default). The steering law is the SR
inverse with gimbal-rate limits, and the torque applied over a control step is exactly
-(H(delta_{k+1}) - H(delta_k)) / T, so momentum is exchanged without error. Euler and
gyroscopic terms (w x I w, w x H) are left out as in the paper's Assumption 2; the result
reports their largest size against the control torque.

Integrator
----------
The structure is linear and time-invariant, so it is discretised exactly: over one control step
T the control torque is constant (zero-order hold, matrix exponential) and the disturbance is a
sum of harmonics of constant complex amplitude (gimbal angles frozen at mid-step), whose
response is the exact integral int_0^T e^{A(T-s)} B e^{i w s} ds, from the exponential of the
block matrix [[A, B], [0, i w E]]. For these inputs no step-size error arises, however stiff the
struts (up to 30 Hz modes) or fast the disturbance (100 Hz and harmonics). Outputs between
control instants are rebuilt, vectorised, at the output step h = T / N from the same exact
formulas. Only the nonlinear parts (quaternion, PID, steering) run in a Python loop, at the
control rate (200 Hz by default: 20 000 steps for 100 s).

The output step must resolve the highest disturbance harmonic: at least
``MIN_SAMPLES_PER_PERIOD`` samples per period; a coarser step is refused (it would alias the
jitter in every history and estimate).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .cmg import PhasorPattern, cluster_momentum, steering_rates
from .errors import DesignError
from .geometry import skew
from .layout import (BUS_ROTATION, BUS_TRANSLATION, MODES, PAYLOAD_ROTATION, PAYLOAD_TRANSLATION, RIGID_DOFS,
                     RIGID_ROTATION, RIGID_TRANSLATION, TORQUE, dof_count)
from .control_law import ControlLaw, control_law, sampled_closed_loop, zoh
from .structure import build_model, first_order

__all__ = ["simulate", "SimulationResult", "Jitter", "LinearPlant", "linear_plant", "rigid_mount_reduction",
           "bus_rate_response", "harmonic_rate_response", "quaternion_from_euler_deg", "euler_deg_from_quaternion",
           "control_step", "check_steps", "MIN_SAMPLES_PER_PERIOD", "MOUNTINGS", "DEFAULT_CONTROL_STEP_S"]

#: Output samples required per period of the highest disturbance harmonic.
MIN_SAMPLES_PER_PERIOD = 8
MOUNTINGS = ("vip", "rigid")
#: Control step of a continuous design when none is given (s): 200 Hz.
DEFAULT_CONTROL_STEP_S = 5e-3
#: Relative difference between a given control step and the design's period taken as rounding.
CONTROL_STEP_REL_TOL = 1e-9


# ----------------------------------------------------------------------------------------------
# Quaternions (scalar first, body relative to the reference frame)
# ----------------------------------------------------------------------------------------------

def _qmul(p, q):
    p0, pv = p[0], p[1:]
    q0, qv = q[0], q[1:]
    return np.concatenate([[p0 * q0 - pv @ qv], p0 * qv + q0 * pv + np.cross(pv, qv)])


def _q_from_rotvec(v):
    a = math.sqrt(float(v @ v))
    if a < 1e-300:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(a / 2)], math.sin(a / 2) / a * v])


def quaternion_from_euler_deg(roll_pitch_yaw_deg):
    """Unit quaternion (scalar first) of 3-2-1 Euler angles (roll x, pitch y, yaw z) in degrees."""
    r, p, y = np.radians(np.asarray(roll_pitch_yaw_deg, float))
    qx = np.array([math.cos(r / 2), math.sin(r / 2), 0.0, 0.0])
    qy = np.array([math.cos(p / 2), 0.0, math.sin(p / 2), 0.0])
    qz = np.array([math.cos(y / 2), 0.0, 0.0, math.sin(y / 2)])
    return _qmul(_qmul(qz, qy), qx)


def euler_deg_from_quaternion(q):
    """3-2-1 Euler angles (roll, pitch, yaw) in degrees of quaternions, shape (..., 3)."""
    q = np.asarray(q, float)
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1**2 + q2**2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1.0, 1.0))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2**2 + q3**2))
    return np.degrees(np.stack([roll, pitch, yaw], axis=-1))


# ----------------------------------------------------------------------------------------------
# Linear plants
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LinearPlant:
    """M x'' + C x' + K x = U u for one mounting; u is the payload wrench about o_u.

    Attributes
    ----------
    mounting : str
        ``"vip"`` or ``"rigid"``.
    M, C, K : ndarray, shape (n, n)
    U : ndarray, shape (n, 6)
        Force and torque on the payload; columns 3-5 carry the CMG torque.
    bus_rotation : ndarray of int, shape (3,)
        Indices of theta_b in x.
    translations : ndarray, shape (n, 3)
        Rigid translation modes (no stiffness, unreachable by a torque).
    relaxation : StrutRelaxation or None
        Three-parameter struts' series branches (:func:`vipopt.structure.first_order`); None
        for two-parameter struts and for the rigid mounting.
    """

    mounting: str
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    U: np.ndarray
    bus_rotation: np.ndarray
    translations: np.ndarray
    relaxation: object = None

    def dynamic_stiffness(self, omega_rad_s):
        """-w^2 M + jw C + K, with the relaxing struts' y(jw) g g^T, shape (len(w), n, n)."""
        w = np.asarray(omega_rad_s, float)
        Z = -(w[:, None, None] ** 2) * self.M + 1j * w[:, None, None] * self.C + self.K
        return Z if self.relaxation is None else Z + self.relaxation.dynamic_stiffness(w)

    def projected_relaxation(self, W):
        """:attr:`relaxation` in coordinates x = W y (None without it)."""
        return None if self.relaxation is None else self.relaxation.project(W)


def rigid_mount_reduction(design):
    """Constraint matrix T with x = T x_r, x_r = [b, theta_b, q_f], payload rigidly on the bus.

    t = b + theta_b x r_u (r_u = r_db + h e_z, the point o_u from o_b), theta_p = theta_b; the
    reduced model is T^T M T, T^T C T, T^T K T, T^T U (strut terms vanish: no elongation).
    The columns of b and theta_b are the rigid-body modes (RIGID_TRANSLATION, RIGID_ROTATION).
    """
    n = dof_count([a.mode_count for a in design.arrays])
    r_u = np.asarray(design.bus.base_platform_offset_m, float) + [0.0, 0.0, design.struts.joint_plane_separation_m]
    T = np.zeros((n, n - 6))
    T[PAYLOAD_TRANSLATION, RIGID_TRANSLATION] = np.eye(3)
    T[PAYLOAD_TRANSLATION, RIGID_ROTATION] = -skew(r_u)
    T[PAYLOAD_ROTATION, RIGID_ROTATION] = np.eye(3)
    T[BUS_TRANSLATION, RIGID_TRANSLATION] = np.eye(3)
    T[BUS_ROTATION, RIGID_ROTATION] = np.eye(3)
    T[MODES, 6:] = np.eye(n - RIGID_DOFS)
    return T


def linear_plant(design, mounting="vip", model=None):
    """The linear structure of one mounting (see :class:`LinearPlant`)."""
    if mounting not in MOUNTINGS:
        raise ValueError(f"mounting: expected one of {MOUNTINGS}, found {mounting!r}")
    model = build_model(design) if model is None else model
    if mounting == "vip":
        return LinearPlant("vip", model.M, model.C, model.K, model.U, np.arange(RIGID_DOFS)[BUS_ROTATION],
                           model.rigid_modes[:, RIGID_TRANSLATION], model.relaxation)
    T = rigid_mount_reduction(design)
    n_r = T.shape[1]
    # reduced coordinates [b, theta_b, q_f]: b and theta_b in the rigid-mode column order
    trans = np.zeros((n_r, 3))
    trans[RIGID_TRANSLATION, :] = np.eye(3)
    return LinearPlant("rigid", T.T @ model.M @ T, T.T @ model.C @ T, T.T @ model.K @ T, T.T @ model.U,
                       np.arange(6)[RIGID_ROTATION], trans)


def bus_rate_response(plant, controller, omega_rad_s, closed=True):
    """Bus rate per payload wrench at each frequency, by a direct solve of one mounting's structure.

    Solves (-w^2 M + i w C + K + S_c k(iw) S_b^T) x = U for each w > 0, with the continuous PID
    k(iw) = K_p + K_i / (iw) + i w K_d acting from the bus attitude on the payload torque rows
    (left out when ``closed`` is False); the bus rate is i w x_b.

    Parameters
    ----------
    plant : LinearPlant
    controller : Controller
    omega_rad_s : array_like
        Positive angular frequencies (rad/s).
    closed : bool

    Returns
    -------
    ndarray, shape (len(w), 3, 6), complex
        Bus rate (rad/s) per unit force (N) and torque about o_u (N m).
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, float))
    n = plant.M.shape[0]
    Sb = np.zeros((3, n))
    Sb[np.arange(3), plant.bus_rotation] = 1.0
    jw = 1j * w[:, None, None]
    Z = plant.dynamic_stiffness(w)
    if closed:
        with np.errstate(divide="ignore", invalid="ignore"):
            k = control_law(controller).continuous().response(w)                          # (nw, 3)
        Z = Z + plant.U[:, TORQUE][None] @ (k[:, :, None] * Sb[None])
    x = np.linalg.solve(Z, np.broadcast_to(plant.U, (len(w),) + plant.U.shape))
    return jw * (Sb[None] @ x)


def harmonic_rate_response(design, mounting="vip", gimbal_angles_rad=None, controller=True, model=None):
    """Steady-state bus-rate phasors at every disturbance harmonic, from the frequency domain.

    The bus rate of the harmonic wrench D_k at each harmonic w = h_k Omega, from
    :func:`bus_rate_response` (PID closed, or the structure open).

    Parameters
    ----------
    design : Design
    mounting : {"vip", "rigid"}
    gimbal_angles_rad : array_like, shape (4,), optional
        Frozen gimbal angles (default: the design's initial angles).
    controller : bool
        Close the PID (True) or leave the structure open (False).

    Returns
    -------
    freq_hz : ndarray, shape (H,)
    rate_phasors_rad_s : ndarray, shape (H, 3), complex
        The bus rate is Re(sum_k W_k e^{i w_k t}) (rad/s), body axes x, y, z.
    """
    from .cmg import imbalance_phasors

    cl = design.cmg
    delta = np.radians(cl.initial_gimbal_angles_deg) if gimbal_angles_rad is None else np.asarray(gimbal_angles_rad)
    plant = linear_plant(design, mounting, model)
    D = imbalance_phasors(cl, delta)
    w_all = cl.rotor_speed_rad_s * np.asarray(cl.harmonic_numbers, float)
    rates = bus_rate_response(plant, design.controller, w_all, closed=controller)
    return w_all / (2 * np.pi), np.einsum("hab,hb->ha", rates, D)


# ----------------------------------------------------------------------------------------------
# Result objects
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Jitter:
    """Steady-state attitude-rate jitter over a window at the end of a run.

    Attributes
    ----------
    window_s : tuple of float
        Start and end of the window (s).
    freq_hz : ndarray, shape (H,)
        Disturbance harmonics (Hz).
    phasors_rad_s : ndarray, shape (H, 3), complex
        Least-squares harmonic amplitudes of the bus rate per axis (rate = Re(W e^{i w t})).
    amplitude_rad_s : ndarray, shape (3,)
        Peak of the harmonic part per axis, sum_k |W_k| (the amplitude for one harmonic).
    half_peak_to_peak_rad_s : ndarray, shape (3,)
        Half the peak-to-peak bus rate in the window after removing a quadratic trend: all
        content, array residual vibration included.
    rms_rad_s : ndarray, shape (3,)
        RMS of the detrended rate in the window.
    """

    window_s: tuple
    freq_hz: np.ndarray
    phasors_rad_s: np.ndarray
    amplitude_rad_s: np.ndarray
    half_peak_to_peak_rad_s: np.ndarray
    rms_rad_s: np.ndarray


@dataclass(frozen=True)
class SimulationResult:
    """A time-domain run (fields in the manner of SciPy's OptimizeResult).

    Histories at the output step (``time_s``) hold the bus body rate; histories at the control
    step (``control_time_s``, K + 1 points, or K for per-step quantities) hold the rest.

    Attributes
    ----------
    mounting : str
    success : bool
    status : int
        0 settled; 1 attitude error at the end above 1 % of the initial error.
    message : str
    time_s, bus_rate_rad_s : ndarray, shapes (N,), (N, 3)
    control_time_s : ndarray, shape (K + 1,)
    quaternion : ndarray, shape (K + 1, 4)
    attitude_deg : ndarray, shape (K + 1, 3)
        3-2-1 Euler angles roll, pitch, yaw.
    gimbal_angles_rad : ndarray, shape (K + 1, 4)
    gimbal_rates_rad_s, commanded_torque_n_m, cmg_torque_n_m, measured_rate_rad_s : ndarray
        Per control step, shapes (K, 4), (K, 3), (K, 3), (K, 3). ``commanded_torque_n_m[k]``
        is the PID output computed at sample k; the steering applies it m =
        ``control_delay_periods`` steps later, so ``cmg_torque_n_m[k]`` (the torque the CMGs
        apply over step k) follows ``commanded_torque_n_m[k - m]`` (zero command before k = m).
        ``measured_rate_rad_s`` is the unfiltered rate, the angle increment over the step.
    cluster_momentum_n_m_s : ndarray, shape (K + 1, 3)
    singularity_measure : ndarray, shape (K,)
        det(A A^T) of the steering Jacobian.
    rate_limited_steps : int
        Control steps whose gimbal command was scaled by the rate limit.
    step_s, control_step_s, duration_s : float
    harmonic_freq_hz : ndarray
    sampled_loop_spectral_radius : float
        Of the linearised sampled closed loop (< 1: stable).
    neglected_torque_ratio : float
        max |w x (I w + H)| over max |T_c|: the size of the terms Assumption 2 drops.
    wall_time_s : float
    state : ndarray, shape (K + 1, 2 n)
        The linear structure's state [x, x'] at the control instants (coordinates of
        :func:`linear_plant`).
    """

    mounting: str
    success: bool
    status: int
    message: str
    time_s: np.ndarray
    bus_rate_rad_s: np.ndarray
    control_time_s: np.ndarray
    quaternion: np.ndarray
    attitude_deg: np.ndarray
    gimbal_angles_rad: np.ndarray
    gimbal_rates_rad_s: np.ndarray
    commanded_torque_n_m: np.ndarray
    cmg_torque_n_m: np.ndarray
    measured_rate_rad_s: np.ndarray
    cluster_momentum_n_m_s: np.ndarray
    singularity_measure: np.ndarray
    rate_limited_steps: int
    step_s: float
    control_step_s: float
    duration_s: float
    harmonic_freq_hz: np.ndarray
    sampled_loop_spectral_radius: float
    neglected_torque_ratio: float
    wall_time_s: float
    state: np.ndarray = None

    def __repr__(self):
        return (f"SimulationResult({self.mounting}, {self.duration_s:g} s, success={self.success}, "
                f"{len(self.time_s)} output samples: {self.message})")

    def frame(self):
        """The bus-rate history: ``time_s`` and ``bus_rate_x_rad_s`` ... ``bus_rate_z_rad_s``."""
        import pandas as pd

        return pd.DataFrame({"time_s": self.time_s,
                             **{f"bus_rate_{a}_rad_s": self.bus_rate_rad_s[:, j] for j, a in enumerate("xyz")}})

    def to_json_dict(self):
        """The run's outcome and scalars (not the histories; see :meth:`frame`)."""
        num = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
        return {"mounting": self.mounting, "success": bool(self.success), "status": int(self.status),
                "message": self.message, "duration_s": float(self.duration_s), "step_s": float(self.step_s),
                "control_step_s": float(self.control_step_s), "rate_limited_steps": int(self.rate_limited_steps),
                "harmonic_freq_hz": [float(f) for f in self.harmonic_freq_hz],
                "sampled_loop_spectral_radius": num(self.sampled_loop_spectral_radius),
                "neglected_torque_ratio": num(self.neglected_torque_ratio), "wall_time_s": float(self.wall_time_s),
                "final_attitude_deg": [float(a) for a in self.attitude_deg[-1]]}

    def jitter(self, window_s=10.0):
        """Steady-state rate jitter over the last ``window_s`` seconds (see :class:`Jitter`)."""
        t_end = float(self.time_s[-1])
        if not 0 < window_s <= t_end:
            raise ValueError(f"window_s: expected a window within the run (0, {t_end:g}] s, found {window_s!r}")
        sel = self.time_s >= t_end - window_s
        t = self.time_s[sel]
        y = self.bus_rate_rad_s[sel]
        tau = (t - t.mean()) / max(window_s, 1e-12)
        w = 2 * np.pi * np.asarray(self.harmonic_freq_hz, float)
        cols = [np.ones_like(t), tau, tau**2]
        for wk in w:
            cols += [np.cos(wk * t), np.sin(wk * t)]
        X = np.stack(cols, axis=1)
        # Hann-weighted least squares: slow content (array modes, attitude settling) leaks into
        # the harmonic estimate as (bandwidth x window)^-3 instead of ^-1
        wt = np.sqrt(np.sin(np.pi * (t - t[0]) / max(t[-1] - t[0], 1e-300)) ** 2 + 1e-12)[:, None]
        coef, *_ = np.linalg.lstsq(X * wt, y * wt, rcond=None)
        ab = coef[3:].reshape(len(w), 2, 3)
        ph = ab[:, 0, :] - 1j * ab[:, 1, :]
        trend = X[:, :3] @ coef[:3]
        r = y - trend
        return Jitter((t_end - window_s, t_end), w / (2 * np.pi), ph, np.abs(ph).sum(axis=0),
                      0.5 * (r.max(axis=0) - r.min(axis=0)), np.sqrt(np.mean(r**2, axis=0)))


# ----------------------------------------------------------------------------------------------
# Discretisation
# ----------------------------------------------------------------------------------------------

def _zoh(A, B, h):
    n, m = B.shape
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]]) * h)
    return E[:n, :n], E[:n, n:]


def _harmonic_integral(A, B, w, h):
    """int_0^h e^{A(h-s)} B e^{i w s} ds."""
    n, m = B.shape
    blk = np.block([[A.astype(complex), B.astype(complex)], [np.zeros((m, n)), 1j * w * np.eye(m)]])
    return scipy.linalg.expm(blk * h)[:n, n:]


def _simulated_law(controller, control_step_s):
    """The design's :class:`~vipopt.control_law.ControlLaw` sampled at the simulation's step.

    A sampled design keeps its own period (the step equals it, :func:`control_step`); a
    continuous one is sampled at ``control_step_s`` with the same gains and filter.
    """
    law = control_law(controller)
    return ControlLaw(law.kp, law.ki, law.kd, law.filter_time_constant_s, float(control_step_s), law.delay_periods)


def _sampled_loop_radius(plant, law):
    """Spectral radius of the linearised sampled loop (translations removed).

    The loop of :func:`vipopt.control_law.sampled_closed_loop` (filter and delay included) on
    the ZOH discretisation of ``plant`` at the law's period, from commanded torque to theta_b.
    """
    Q, _ = np.linalg.qr(plant.M @ plant.translations, mode="complete")
    W = Q[:, 3:]
    A, B = first_order(W.T @ plant.M @ W, W.T @ plant.C @ W, W.T @ plant.K @ W, W.T @ plant.U[:, TORQUE],
                       plant.projected_relaxation(W))
    Ct = np.hstack([W[plant.bus_rotation], np.zeros((3, A.shape[0] - W.shape[1]))])
    Phi, Gam = zoh(A[None], B[None], law.period_s)
    F, _, _ = sampled_closed_loop(Phi, Gam, Ct[None], law)
    return float(np.abs(np.linalg.eigvals(F[0])).max())


def control_step(design, control_step_s=None, source=None, section="simulate"):
    """The simulation's control step (s) for a design and a requested step.

    A sampled design (``[controller] control_period_s`` set) fixes the step: ``None`` gives
    the period, and a step that differs from it beyond rounding (relative
    ``CONTROL_STEP_REL_TOL``) is refused. A continuous design is sampled at the requested step,
    ``DEFAULT_CONTROL_STEP_S`` when it is ``None``.

    Parameters
    ----------
    design : Design
    control_step_s : float or None
        Requested controller and steering step (s).
    source, section : str, optional
        Names used in error messages (the study file and its section).

    Returns
    -------
    float

    Raises
    ------
    DesignError
        On a step that contradicts the design's control period.
    """
    period = design.controller.control_period_s
    if period is None:
        return DEFAULT_CONTROL_STEP_S if control_step_s is None else control_step_s
    period = float(period)
    if control_step_s is None:
        return period
    if not (isinstance(control_step_s, (int, float)) and abs(control_step_s - period) <= CONTROL_STEP_REL_TOL * period):
        raise DesignError(f"expected the design's [controller] control_period_s ({period!r} s) or no value, found "
                          f"{control_step_s!r}: a sampled controller runs at its own period", source,
                          f"[{section}] control_step_s" if section else "control_step_s")
    return period


def check_steps(design, duration_s, step_s, control_step_s, window_s, source, section):
    """Refuse steps the simulation cannot honour; the number of output steps per control step.

    ``control_step_s`` None stands for the design's control period, else
    ``DEFAULT_CONTROL_STEP_S`` (:func:`control_step`).
    """
    def fail(key, msg):
        raise DesignError(msg, source, f"[{section}] {key}" if section else key)

    for key, v in (("duration_s", duration_s), ("step_s", step_s), ("control_step_s", control_step_s)):
        if v is None and key == "control_step_s":
            continue
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            fail(key, f"expected a positive number of seconds, found {v!r}")
    from_design = control_step_s is None and design.controller.control_period_s is not None
    control_step_s = control_step(design, control_step_s, source, section)
    f_max = design.cmg.disturbance_freq_max_hz
    limit = 1.0 / (MIN_SAMPLES_PER_PERIOD * f_max)
    if step_s > limit * (1 + 1e-12):
        fail("step_s", f"expected at most {limit:.6g} s ({MIN_SAMPLES_PER_PERIOD} samples per period of the highest "
                       f"disturbance harmonic, {f_max:.6g} Hz), found {step_s!r}: the histories would alias")
    ratio = control_step_s / step_s
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        if from_design:
            fail("step_s", f"expected a step that divides the design's [controller] control_period_s "
                           f"({control_step_s!r} s), found {step_s!r}")
        fail("control_step_s", f"expected an integer multiple of step_s ({step_s!r} s), found {control_step_s!r}")
    if control_step_s > duration_s:
        fail("duration_s", f"expected at least one control step ({control_step_s!r} s), found {duration_s!r}")
    if window_s is not None and not (0 < window_s <= duration_s):
        fail("jitter_window_s", f"expected a window within the run (0, {duration_s!r}] s, found {window_s!r}")
    if window_s is not None and window_s * f_max * min(design.cmg.harmonic_numbers) / max(design.cmg.harmonic_numbers) < 10:
        fail("jitter_window_s", f"expected at least 10 periods of the lowest harmonic, found {window_s!r} s")
    return int(round(ratio))


def simulate(design, duration_s=100.0, step_s=5e-4, control_step_s=None, mounting="vip",
             initial_attitude_deg=(1.5, 1.5, 1.5), model=None, source=None, section="simulate"):
    """Simulate the satellite's attitude stabilisation with CMG disturbances.

    Parameters
    ----------
    design : Design
        Structure, controller (gains, derivative filter, control period and delay) and
        ``design.cmg`` (rotors, imbalance, steering).
    duration_s : float
        Simulated time (s).
    step_s : float
        Output step (s): the bus rate is recorded at this step. It must resolve the highest
        disturbance harmonic with ``MIN_SAMPLES_PER_PERIOD`` samples per period.
    control_step_s : float, optional
        Controller and steering step (s), an integer multiple of ``step_s``. A sampled design
        (``[controller] control_period_s``) runs at its period: leave this out or give the same
        value. A continuous design is sampled at this step, ``DEFAULT_CONTROL_STEP_S`` (5 ms)
        when left out (:func:`control_step`).
    mounting : {"vip", "rigid"}
        Payload on the VIP, or rigidly attached to the bus.
    initial_attitude_deg : sequence of 3 float
        3-2-1 Euler angles (roll, pitch, yaw) at t = 0 (deg); the satellite starts at rest.
    model : StructuralModel, optional
    source, section : str, optional
        Names used in error messages (the study file and its section).

    Returns
    -------
    SimulationResult

    Raises
    ------
    DesignError
        On a step too coarse for the disturbance, a step that is not a multiple of the other,
        a control step that contradicts the design's control period, a non-positive duration,
        or a sampled loop that is unstable at the control step.
    """
    start = time.perf_counter()
    if mounting not in MOUNTINGS:
        raise DesignError(f"expected one of {', '.join(MOUNTINGS)}, found {mounting!r}", source,
                          f"[{section}] mounting" if section else "mounting")
    N = check_steps(design, duration_s, step_s, control_step_s, None, source, section)
    T = control_step(design, control_step_s, source, section)
    h = T / N
    K = int(math.ceil(duration_s / T - 1e-9))
    cl = design.cmg
    plant = linear_plant(design, mounting, model)
    law = _simulated_law(design.controller, T)
    radius = _sampled_loop_radius(plant, law)
    if not radius < 1.0:
        what = (f"the design's [controller] control_period_s, {T!r} s" if design.controller.control_period_s
                is not None else f"{T!r} s")
        raise DesignError(f"expected a control step at which the sampled attitude loop is stable, found spectral "
                          f"radius {radius:.6g} at {what}", source,
                          f"[{section}] control_step_s" if section else None)

    n = plant.M.shape[0]
    A, B = first_order(plant.M, plant.C, plant.K, plant.U, plant.relaxation)
    ns = A.shape[0]           # [x; x'] and the relaxing struts' branch forces
    w_h = cl.rotor_speed_rad_s * np.asarray(cl.harmonic_numbers, float)
    H = len(w_h)
    Phi_h, Gam_h = _zoh(A, B, h)
    Psi_h = np.stack([_harmonic_integral(A, B, w, h) for w in w_h])        # (H, ns, 6)
    # sub-step propagators j = 0..N (exact recursions)
    Phi_j = np.zeros((N + 1, ns, ns))
    Gam_j = np.zeros((N + 1, ns, 6))
    Psi_j = np.zeros((N + 1, H, ns, 6), complex)
    Phi_j[0] = np.eye(ns)
    for j in range(N):
        Phi_j[j + 1] = Phi_h @ Phi_j[j]
        Gam_j[j + 1] = Phi_h @ Gam_j[j] + Gam_h
        for k in range(H):
            Psi_j[j + 1, k] = Phi_h @ Psi_j[j, k] + np.exp(1j * w_h[k] * j * h) * Psi_h[k]
    Phi_T, Gam_T = Phi_j[N], Gam_j[N][:, TORQUE]
    Psi_T = np.concatenate(list(Psi_j[N]), axis=1)                         # (ns, H*6)

    kp, ki, kd = law.kp, law.ki, law.kd
    a = law.filter_pole                       # derivative filter, 0 for none
    m = law.delay_periods                     # the steering gets the command of sample k - m
    pattern = PhasorPattern(cl)
    bus = plant.bus_rotation

    X = np.zeros((K + 1, ns))
    U_t = np.zeros((K, 3))
    Dk = np.zeros((K, H, 6), complex)
    q = np.zeros((K + 1, 4))
    delta = np.zeros((K + 1, 4))
    rates = np.zeros((K, 4))
    Tc = np.zeros((K, 3))
    w_meas = np.zeros((K, 3))
    sing = np.zeros(K)
    Hc = np.zeros((K + 1, 3))
    q[0] = quaternion_from_euler_deg(initial_attitude_deg)
    delta[0] = np.radians(cl.initial_gimbal_angles_deg)
    Hc[0] = cluster_momentum(cl, delta[0])
    integ = np.zeros(3)
    w_filt = np.zeros(3)
    no_command = np.zeros(3)
    limited = 0
    x = X[0].copy()
    theta_prev = x[bus].copy()
    for k in range(K):
        t_k = k * T
        qk = q[k]
        e = 2.0 * math.copysign(1.0, qk[0]) * qk[1:]
        wm = (x[bus] - theta_prev) / T if k > 0 else x[n + bus]
        w_filt = a * w_filt + (1.0 - a) * wm if a else wm
        tc = -(kp * e + ki * integ + kd * w_filt)
        integ = integ + T * e
        Tc[k] = tc
        applied = tc if m == 0 else (Tc[k - m] if k >= m else no_command)
        rk, sing[k], lim = steering_rates(cl, delta[k], -applied)
        limited += lim
        d_next = delta[k] + T * rk
        H_next = cluster_momentum(cl, d_next)
        tau = -(H_next - Hc[k]) / T
        D = pattern.phasors(delta[k] + 0.5 * T * rk)
        phase = np.exp(1j * w_h * t_k)
        x_next = Phi_T @ x + Gam_T @ tau + (Psi_T @ (D * phase[:, None]).ravel()).real
        dtheta = x_next[bus] - x[bus]
        qn = _qmul(qk, _q_from_rotvec(dtheta))
        q[k + 1] = qn / math.sqrt(float(qn @ qn))
        theta_prev = x[bus].copy()
        x = x_next
        X[k + 1] = x
        U_t[k], Dk[k], delta[k + 1], rates[k], w_meas[k], Hc[k + 1] = tau, D, d_next, rk, wm, H_next

    # rebuild the bus rate at the output step, vectorised
    rows = n + bus
    CPhi = Phi_j[:N, rows, :]                     # (N, 3, ns)
    CGam = Gam_j[:N, rows, TORQUE]                # (N, 3, 3)
    CPsi = Psi_j[:N, :, rows, :]                  # (N, H, 3, 6)
    phase = np.exp(1j * np.outer(np.arange(K) * T, w_h))                  # (K, H)
    Y = np.einsum("jon,kn->kjo", CPhi, X[:K]) + np.einsum("joc,kc->kjo", CGam, U_t)
    Y += np.einsum("jhoc,khc->kjo", CPsi, Dk * phase[:, :, None]).real
    time_s = np.concatenate([(np.arange(K)[:, None] * T + np.arange(N)[None, :] * h).ravel(), [K * T]])
    bus_rate = np.concatenate([Y.reshape(K * N, 3), X[K:, rows]], axis=0)

    # size of the terms Assumption 2 drops: w x (I_b w) and w x H against the control torque
    w_c = X[:, rows]
    Ib = plant.M[np.ix_(bus, bus)]
    gyro = np.cross(w_c, w_c @ Ib.T + Hc)
    neglected = float(np.linalg.norm(gyro, axis=1).max() / max(np.linalg.norm(Tc, axis=1).max(), 1e-300))

    att = euler_deg_from_quaternion(q)
    e_end = float(np.abs(2 * q[-1, 1:]).max())
    e_0 = float(np.abs(2 * q[0, 1:]).max())
    status = 0 if e_end <= max(0.01 * e_0, 1e-6) else 1  # 1e-6 rad: a run that starts at rest on target
    msg = ("attitude settled" if status == 0 else
           f"attitude error at the end {math.degrees(e_end):.3g} deg, above 1 % of the initial error")
    return SimulationResult(
        mounting=mounting, success=status == 0, status=status, message=msg, time_s=time_s, bus_rate_rad_s=bus_rate,
        control_time_s=np.arange(K + 1) * T, quaternion=q, attitude_deg=att, gimbal_angles_rad=delta,
        gimbal_rates_rad_s=rates, commanded_torque_n_m=Tc, cmg_torque_n_m=U_t, measured_rate_rad_s=w_meas,
        cluster_momentum_n_m_s=Hc, singularity_measure=sing, rate_limited_steps=int(limited), step_s=h,
        control_step_s=T, duration_s=K * T, harmonic_freq_hz=w_h / (2 * np.pi), sampled_loop_spectral_radius=radius,
        neglected_torque_ratio=neglected, wall_time_s=time.perf_counter() - start, state=X)
