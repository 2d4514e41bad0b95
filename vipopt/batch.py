"""Batched evaluation of the full requirement set for many designs at once.

Every step is vectorised across designs with numpy:

1. The matrices of all N designs are assembled together (:func:`vipopt.structure.assemble` with
   stacked parameters), projected on the flexible subspace (stacked QR), and their flexible
   state matrices diagonalised in one stacked ``eig``. The rigid-body modes are handled
   analytically, so the defective full A is never diagonalised.
2. Frequency responses come from the modal residues, G(jw) = sum_k R_k / (jw - lambda_k), on a
   grid that is refined around every pole (and, for the torque band, every transmission zero)
   of each design, so a lightly damped mode is never between grid points.
3. Extrema are refined by vectorised golden-section search; gain and phase crossings by a
   vectorised Illinois (regula falsi) iteration to machine precision, on the same exact modal
   response.
4. Closed-loop stability comes from stacked eigenvalues of the closed-loop state matrices.

:func:`evaluate_batch` returns the same quantities as :func:`vipopt.requirements.evaluate`; the
tests check them against the single-design path design by design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .design import AXES, DIRECTIONS
from .margins import closed_loop_matrix, plant_realisation
from .structure import first_order, parametric_structure, rigid_body_modes

__all__ = ["BatchInputs", "BatchResult", "evaluate_batch", "inputs_from_designs"]

TWO_PI = 2.0 * np.pi
_GOLD = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass
class BatchInputs:
    """Parameters that vary across the N designs of a batch (all in SI units).

    Attributes
    ----------
    stiffness_n_per_m, damping_n_s_per_m : ndarray, shape (N, n_struts)
    array_fundamental_hz : ndarray, shape (N,)
        Lowest array mode; the others keep their ratios to it.
    array_damping_ratio : ndarray, shape (N,)
        Damping ratio of every array mode.
    bus_inertia_kg_m2 : ndarray, shape (N, 3, 3), optional
        Bus inertia about its mass centre; the base design's when None.
    """

    stiffness_n_per_m: np.ndarray
    damping_n_s_per_m: np.ndarray
    array_fundamental_hz: np.ndarray
    array_damping_ratio: np.ndarray
    bus_inertia_kg_m2: np.ndarray | None = None

    def __len__(self):
        return len(self.stiffness_n_per_m)

    def design(self, base, i):
        """The i-th design as a :class:`~vipopt.design.Design`."""
        import dataclasses

        d = base.with_struts(self.stiffness_n_per_m[i], self.damping_n_s_per_m[i])
        if base.arrays:
            d = d.with_arrays(fundamental_hz=float(self.array_fundamental_hz[i]),
                              damping_ratio=float(self.array_damping_ratio[i]))
        if self.bus_inertia_kg_m2 is not None:
            d = d.replace(bus=dataclasses.replace(d.bus, inertia_kg_m2=np.array(self.bus_inertia_kg_m2[i])))
        return d


def inputs_from_designs(base, designs):
    """BatchInputs for designs that differ from ``base`` only in the batch parameters."""
    k = np.array([d.struts.stiffness_n_per_m for d in designs], float)
    c = np.array([d.struts.damping_n_s_per_m for d in designs], float)
    f = np.array([min(float(np.min(a.frequencies_hz)) for a in d.arrays) if d.arrays else 1.0 for d in designs])
    z = np.array([float(d.arrays[0].damping_ratio[0]) if d.arrays else 0.0 for d in designs])
    inertia = np.array([d.bus.inertia_kg_m2 for d in designs], float)
    return BatchInputs(k, c, f, z, inertia)


@dataclass
class BatchResult:
    """Requirement quantities of N designs (arrays over the first axis).

    Attributes
    ----------
    isolation_peak : ndarray, shape (N, 6)
        Largest |G_ii| for f >= isolation band edge, per direction x..rz.
    isolation_peak_freq_hz : ndarray, shape (N, 6)
    torque_deviation : ndarray, shape (N, 3)
        Largest | |G_ii| - 1 | for 0 <= f <= torque band edge, rx, ry, rz.
    torque_deviation_freq_hz : ndarray, shape (N, 3)
    gain_margin_db, phase_margin_deg, gain_crossover_hz, phase_crossover_hz, bandwidth_hz :
        ndarray, shape (N, 3), per axis x, y, z.
    spectral_abscissa : ndarray, shape (N,)
    feasible : ndarray of bool, shape (N,)
    passed : dict
        Requirement name (as in :func:`vipopt.requirements.evaluate`) to a bool array.
    """

    isolation_peak: np.ndarray
    isolation_peak_freq_hz: np.ndarray
    torque_deviation: np.ndarray
    torque_deviation_freq_hz: np.ndarray
    gain_margin_db: np.ndarray
    phase_margin_deg: np.ndarray
    gain_crossover_hz: np.ndarray
    phase_crossover_hz: np.ndarray
    bandwidth_hz: np.ndarray
    spectral_abscissa: np.ndarray
    feasible: np.ndarray
    passed: dict

    def frame(self):
        """All quantities as a pandas DataFrame, one row per design, unit-suffixed columns."""
        import pandas as pd

        cols = {}
        for j, d in enumerate(DIRECTIONS):
            cols[f"isolation_peak_{d}"] = self.isolation_peak[:, j]
        for j, d in enumerate(("rx", "ry", "rz")):
            cols[f"torque_deviation_{d}"] = self.torque_deviation[:, j]
        for j, a in enumerate(AXES):
            cols[f"gain_margin_db_{a}"] = self.gain_margin_db[:, j]
            cols[f"phase_margin_deg_{a}"] = self.phase_margin_deg[:, j]
            cols[f"bandwidth_hz_{a}"] = self.bandwidth_hz[:, j]
        cols["closed_loop_spectral_abscissa_per_s"] = self.spectral_abscissa
        for name, ok in self.passed.items():
            cols[f"pass_{name}"] = ok
        cols["feasible"] = self.feasible
        return pd.DataFrame(cols)


# ----------------------------------------------------------------------------------------------
# Assembly and modal decomposition
# ----------------------------------------------------------------------------------------------

class _Modal:
    """Stacked flexible realisations of N designs and their modal residues."""

    def __init__(self, base, inputs):
        ps = parametric_structure(base)
        N = len(inputs)
        n = ps.M.shape[0]
        M = np.broadcast_to(ps.M, (N, n, n)).copy()
        if inputs.bus_inertia_kg_m2 is not None:
            c_b = np.asarray(base.bus.mass_centre_offset_m, float)
            shift = base.bus.mass_kg * (c_b @ c_b * np.eye(3) - np.outer(c_b, c_b))
            M[:, 9:12, 9:12] = np.asarray(inputs.bus_inertia_kg_m2, float) + shift
        k = np.asarray(inputs.stiffness_n_per_m, float)
        c = np.asarray(inputs.damping_n_s_per_m, float)
        K = np.einsum("ni,ijk->njk", k, ps.K_unit)
        C = np.einsum("ni,ijk->njk", c, ps.K_unit)
        K_e = np.einsum("ni,ijk->njk", k, ps.E_unit)
        C_e = np.einsum("ni,ijk->njk", c, ps.E_unit)
        m_total = len(ps.mode_ratio)
        if m_total:
            w = TWO_PI * np.asarray(inputs.array_fundamental_hz, float)[:, None] * ps.mode_ratio[None, :]
            z = np.asarray(inputs.array_damping_ratio, float)[:, None] * np.ones(m_total)
            idx = 12 + np.arange(m_total)
            K[:, idx, idx] += w * w
            C[:, idx, idx] += 2.0 * z * w
        Phi = rigid_body_modes(base)
        MPhi = M @ Phi
        Qfull, _ = np.linalg.qr(MPhi, mode="complete")
        Q = Qfull[:, :, 6:]
        Qt = np.swapaxes(Q, 1, 2)
        nf = n - 6
        A, B = first_order(Qt @ M @ Q, Qt @ C @ Q, Qt @ K @ Q, Qt @ ps.U)
        Cz = np.concatenate([K_e @ Q, C_e @ Q], axis=2)
        C_theta = np.concatenate([Q[:, 9:12, :], np.zeros((N, 3, nf))], axis=2)
        lam, V = np.linalg.eig(A)
        W = np.linalg.solve(V, B.astype(complex))
        CV = Cz @ V
        self.N, self.nf = N, nf
        self.lam = lam
        self.A, self.B, self.Cz, self.C_theta = A, B, Cz, C_theta
        self.res_diag = np.einsum("nik,nki->nik", CV, W)  # (N, 6, 2nf): residues of G_ii
        CthV = C_theta @ V
        self.res_plant_coupled = np.einsum("nak,nkb->nkab", CthV, W[:, :, 3:6])  # (N, 2nf, 3, 3)
        self.res_rot = np.einsum("nak,nkb->nkab", CV[:, 3:6, :], W[:, :, 3:6])
        PhiT = Phi.T
        # an undamped mode that a channel cannot see must not appear in it through rounding
        undamped = np.abs(lam.real) <= 1e-13 * np.abs(lam)
        if undamped.any():
            def clean(res, axes):
                mag = np.abs(res)
                scale = mag.max(axis=axes, keepdims=True)
                und = undamped.reshape(undamped.shape + (1,) * (res.ndim - 2)) if res.shape[1] == lam.shape[1] \
                    else undamped[:, None, :]
                res[und & (mag <= 1e-9 * scale)] = 0.0

            clean(self.res_diag, 2)
            clean(self.res_plant_coupled, 1)
            clean(self.res_rot, 1)
        self.rigid_gain = Phi[9:12][None] @ np.linalg.solve(PhiT[None] @ MPhi,
                                                            np.broadcast_to(PhiT @ ps.U[:, 3:6], (N, 6, 3)))
        self.Ib_inv = np.linalg.inv(M[:, 9:12, 9:12])
        self.M, self.K, self.C, self.U, self.Phi = M, K, C, ps.U, Phi
        self.loop_model = base.controller.loop_model
        ctrl = base.controller
        self.kp = np.asarray(ctrl.proportional_gain_n_m_per_rad, float)
        self.ki = np.asarray(ctrl.integral_gain_n_m_per_rad_s, float)
        self.kd = np.asarray(ctrl.derivative_gain_n_m_s_per_rad, float)

    # responses on per-design grids w (N, nw), or at scattered points of chosen designs

    def modal_sum(self, w, res, block=32):
        """sum_k res[:, k, :] / (jw - lambda_k) on a grid w (N, nw): shape (N, nw, r).

        Computed in frequency blocks so that the Cauchy matrix stays small (memory traffic, not
        arithmetic, dominates otherwise).
        """
        N, nw = w.shape
        out = np.empty((N, nw, res.shape[2]), complex)
        lam = self.lam[:, None, :]
        for start in range(0, nw, block):
            sl = slice(start, start + block)
            out[:, sl] = (1.0 / (1j * w[:, sl, None] - lam)) @ res
        return out

    def g_diag_all(self, w):
        """G_ii(jw) for all six channels on a grid, shape (N, nw, 6) (complex)."""
        return self.modal_sum(w, np.swapaxes(self.res_diag, 1, 2))

    def plant_grid(self, w):
        """P(jw) on a grid, shape (N, nw, 3, 3)."""
        N, nw = w.shape
        if self.loop_model == "coupled":
            flex = self.modal_sum(w, self.res_plant_coupled.reshape(N, -1, 9)).reshape(N, nw, 3, 3)
            return -self.rigid_gain[:, None] / (w[:, :, None, None] ** 2) + flex
        G = self.modal_sum(w, self.res_rot.reshape(N, -1, 9)).reshape(N, nw, 3, 3)
        return -(self.Ib_inv[:, None] @ G) / (w[:, :, None, None] ** 2)

    def loop_from_plant(self, P, w, axis):
        """L_i from P(jw); w has P's leading shape."""
        s = 1j * w
        k = [self.kp[j] + self.ki[j] / s + self.kd[j] * s for j in range(3)]
        kk = [np.zeros_like(k[j]) if j == axis else k[j] for j in range(3)]
        A = np.empty(P.shape, complex)
        for a in range(3):
            for b in range(3):
                A[..., a, b] = (1.0 if a == b else 0.0) + P[..., a, b] * kk[b]
        inv = _inv3(A)
        return k[axis] * np.einsum("...j,...j->...", inv[..., axis, :], P[..., :, axis])

    def channel_evaluator(self, channel):
        """fun(rows, w) -> |G_ii(jw)| at scattered points, gathering the modal data once."""
        cache = {}

        def fun(rows, w):
            key = id(rows)
            if key not in cache:
                cache.clear()
                cache[key] = (self.lam[rows], self.res_diag[rows, channel, :])
            lam, r = cache[key]
            return np.abs(np.einsum("mk,mk->m", r, 1.0 / (1j * w[:, None] - lam)))

        return fun

    def gather(self, rows):
        """Per-point copies of the modal data for scattered evaluation at design rows."""
        g = {"lam": self.lam[rows]}
        if self.loop_model == "coupled":
            g["res"] = self.res_plant_coupled[rows].reshape(len(rows), -1, 9)
            g["rigid"] = self.rigid_gain[rows]
        else:
            g["res"] = self.res_rot[rows].reshape(len(rows), -1, 9)
            g["Ibi"] = self.Ib_inv[rows]
        return g

    def loop_gathered(self, g, w, axis):
        """L_i at scattered points w (m,) from :meth:`gather` data."""
        C = 1.0 / (1j * w[:, None] - g["lam"])
        flex = (C[:, None, :] @ g["res"]).reshape(-1, 3, 3)
        if self.loop_model == "coupled":
            P = -g["rigid"] / (w[:, None, None] ** 2) + flex
        else:
            P = -(g["Ibi"] @ flex) / (w[:, None, None] ** 2)
        return self.loop_from_plant(P, w, axis)

    def loops_from_plant(self, P, w):
        """All three loop-at-a-time L_i from one inverse: L_i = k_i T_ii / (1 - k_i T_ii).

        T = (E + P K)^-1 P with every loop closed; opening loop i leaves the channel
        h_i = T_ii / (1 - k_i T_ii) that loop i sees with the others closed.
        """
        s = 1j * w
        k = np.stack([self.kp[j] + self.ki[j] / s + self.kd[j] * s for j in range(3)], axis=-1)
        A = P * k[..., None, :]
        A[..., 0, 0] += 1.0
        A[..., 1, 1] += 1.0
        A[..., 2, 2] += 1.0
        T = _inv3(A) @ P
        kt = k * np.diagonal(T, axis1=-2, axis2=-1)
        return kt / (1.0 - kt)

def _inv3(A):
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    co00, co01, co02 = e * i - f * h, -(d * i - f * g), d * h - e * g
    det = a * co00 + b * co01 + c * co02
    out = np.empty(A.shape, complex)
    out[..., 0, 0], out[..., 1, 0], out[..., 2, 0] = co00, co01, co02
    out[..., 0, 1], out[..., 1, 1], out[..., 2, 1] = -(b * i - c * h), a * i - c * g, -(a * h - b * g)
    out[..., 0, 2], out[..., 1, 2], out[..., 2, 2] = b * f - c * e, -(a * f - c * d), a * e - b * d
    return out / det[..., None, None]


# ----------------------------------------------------------------------------------------------
# Grids and vectorised refinement
# ----------------------------------------------------------------------------------------------

def _anchor_points(roots, offsets):
    """Frequencies |Im r| (1 + zeta o) around each root r, shape (N, n_roots * len(offsets)).

    Offsets beyond +-0.5 relative are dropped (NaN; :func:`_grid` compacts them away), the
    edges +-0.5 themselves kept.
    """
    mag = np.abs(roots)
    zeta = np.clip(np.where(mag > 0, -roots.real / np.maximum(mag, 1e-300), 1.0), 1e-9, 0.5)
    wd = np.abs(roots.imag)
    rel = zeta[:, :, None] * np.asarray(offsets)[None, None, :]
    rel = np.where(np.abs(rel) <= 0.5, rel, np.nan)
    edges = np.broadcast_to(np.array([-0.5, 0.5]), rel.shape[:2] + (2,))
    pts = wd[:, :, None] * (1.0 + np.concatenate([rel, edges], axis=2))
    return pts.reshape(len(roots), -1)


def _roots_in_band(roots, lo, hi, margin=2.0):
    """The roots whose damped frequency may matter in [lo, hi], as a rectangular (N, m) array.

    Roots are sorted by |Im| per design; the columns kept are those where any design has a root
    within [lo / margin, hi * margin]. Rows with fewer such roots repeat an out-of-band root,
    which only adds grid points outside the band (clipped to its edges).
    """
    # one root of each conjugate pair: the half with the larger imaginary parts
    half = np.take_along_axis(roots, np.argsort(-roots.imag, axis=1), axis=1)[:, : (roots.shape[1] + 1) // 2]
    order = np.argsort(np.abs(half.imag), axis=1)
    r = np.take_along_axis(half, order, axis=1)
    f = np.abs(r.imag)
    inside = (f >= lo / margin) & (f <= hi * margin)
    cols = np.nonzero(inside.any(axis=0))[0]
    return r[:, cols]


def _grid(base_w, anchors, lo, hi):
    """Sorted per-design grid of the base points and the anchors inside [lo, hi].

    Rows are padded to a common length by repeating their last point (a repeated point adds no
    sign change and no extremum).
    """
    N = anchors.shape[0]
    w = np.concatenate([np.broadcast_to(base_w, (N, len(base_w))), anchors], axis=1)
    w = np.where((w >= lo) & (w <= hi), w, np.nan)
    w = np.sort(w, axis=1)  # NaN last
    count = np.sum(~np.isnan(w), axis=1)
    w = w[:, : max(int(count.max()), 1)]
    last = w[np.arange(N), np.maximum(count - 1, 0)]
    return np.where(np.isnan(w), last[:, None], w)


def _golden_max(fun, a, b, sign=1.0, iterations=32):
    """Vectorised golden-section search for the maximum (sign=+1) or minimum (-1) on [a, b]."""
    c = b - _GOLD * (b - a)
    d = a + _GOLD * (b - a)
    fc, fd = sign * fun(c), sign * fun(d)
    for _ in range(iterations):
        left = fc >= fd
        a_new = np.where(left, a, c)
        b_new = np.where(left, d, b)
        c_new = np.where(left, b_new - _GOLD * (b_new - a_new), d)
        d_new = np.where(left, c, a_new + _GOLD * (b_new - a_new))
        fx = sign * fun(np.where(left, c_new, d_new))
        fc, fd = np.where(left, fx, fd), np.where(left, fc, fx)
        a, b, c, d = a_new, b_new, c_new, d_new
    x = 0.5 * (a + b)
    return x, fun(x)


def _extrema_on_grid(w, g, fun_at, kind="max", top=3):
    """Best of the grid and of refined local extrema, per row.

    The ``top`` best interior local extrema are refined between their neighbours, and so is the
    interval next to each band edge (an extremum just inside the edge can lie between the edge
    and its neighbour). fun_at(rows, w_flat) evaluates at frequencies w_flat for design rows.
    """
    sign = 1.0 if kind == "max" else -1.0
    sg = sign * g
    N, nw = g.shape
    k_best = np.argmax(sg, axis=1)
    best_val = g[np.arange(N), k_best].copy()
    best_w = w[np.arange(N), k_best].copy()
    interior = np.zeros_like(sg, bool)
    # strictly above the left neighbour: a run of repeated points (coinciding anchors, padding)
    # counts once
    interior[:, 1:-1] = (sg[:, 1:-1] > sg[:, :-2]) & (sg[:, 1:-1] >= sg[:, 2:])
    masked = np.where(interior, sg, -np.inf)
    order = np.argsort(-masked, axis=1)[:, :top]
    rows = np.repeat(np.arange(N), order.shape[1])
    cols = order.ravel()
    valid = np.isfinite(masked[rows, cols])
    rows, cols = rows[valid], cols[valid]
    a, b = w[rows, cols - 1], w[rows, cols + 1]
    # the two edge intervals of every row (rows may end in repeated padding points)
    ends = np.arange(N)
    k_last = np.argmax(w == w[:, -1:], axis=1)
    k_first = np.argmax(w > w[:, :1], axis=1)
    rows = np.concatenate([rows, ends, ends])
    a = np.concatenate([a, w[:, 0], w[ends, np.maximum(k_last - 1, 0)]])
    b = np.concatenate([b, w[ends, k_first], w[:, -1]])
    ok = b > a
    rows, a, b = rows[ok], a[ok], b[ok]
    if len(rows):
        x, fx = _golden_max(lambda ww: fun_at(rows, ww), a, b, sign)
        improve = sign * fx > sign * best_val[rows]
        for r, xv, fv in zip(rows[improve], x[improve], fx[improve]):
            if sign * fv > sign * best_val[r]:
                best_val[r], best_w[r] = fv, xv
    return best_val, best_w


def _brackets(w, f, fun_rows):
    """Every bracket of a sign change of f along each row, including pairs hidden between two
    grid points: each interior local extremum of f without a sign change next to it is refined
    (golden section); if it has the opposite sign, both sides become brackets.

    Returns rows, lower and upper ends, and the function values there.
    """
    r, k = np.nonzero(f[:, :-1] * f[:, 1:] < 0)
    rows, lo, hi, flo, fhi = [r], [w[r, k]], [w[r, k + 1]], [f[r, k]], [f[r, k + 1]]
    mid = f[:, 1:-1]
    left, right = f[:, :-2], f[:, 2:]
    bump = ((mid > left) & (mid > right) & (mid < 0)) | ((mid < left) & (mid < right) & (mid > 0))
    # only bumps whose value is within ten times the local variation of zero can hide a pair:
    # the grid resolves every resonance at its own width, so a refined extremum moves from the
    # sampled one by less than the difference to its neighbours (a factor of ten to spare)
    bump &= np.abs(mid) < 10.0 * np.maximum(np.abs(mid - left), np.abs(mid - right))
    rr, kk = np.nonzero(bump)
    kk = kk + 1
    if len(rr):
        sign = np.where(f[rr, kk] < 0, 1.0, -1.0)  # search towards zero
        x, fx = _golden_max(lambda ww: sign * fun_rows(rr, ww), w[rr, kk - 1], w[rr, kk + 1], 1.0, iterations=24)
        fx = sign * fx
        hit = fx * f[rr, kk] < 0
        for a_, b_, fa_, fb_ in ((w[rr, kk - 1], x, f[rr, kk - 1], fx), (x, w[rr, kk + 1], fx, f[rr, kk + 1])):
            rows.append(rr[hit])
            lo.append(a_[hit])
            hi.append(b_[hit])
            flo.append(fa_[hit])
            fhi.append(fb_[hit])
    return (np.concatenate(rows), np.concatenate(lo), np.concatenate(hi), np.concatenate(flo), np.concatenate(fhi))


def _illinois(fun, a, b, fa, fb, iterations=60, rtol=1e-14, ftol=1e-13):
    """Vectorised Illinois iteration on brackets with fa * fb < 0; returns the roots.

    A bracket is frozen once it is narrower than rtol relative or its last value is below
    ftol; the iteration stops when all are.
    """
    done = np.zeros(len(a), bool)
    for _ in range(iterations):
        denom = fb - fa
        c = np.where(denom != 0, (a * fb - b * fa) / np.where(denom != 0, denom, 1.0), 0.5 * (a + b))
        c = np.where((c > np.minimum(a, b)) & (c < np.maximum(a, b)), c, 0.5 * (a + b))
        c = np.where(done, b, c)
        fc = np.where(done, fb, fun(c))
        flip = (fc * fb < 0) & ~done
        keep = ~flip & ~done
        a, fa = np.where(flip, b, a), np.where(flip, fb, np.where(keep, 0.5 * fa, fa))
        b, fb = c, fc
        done |= (np.abs(b - a) <= rtol * np.abs(b)) | (np.abs(fb) <= ftol)
        if np.all(done):
            break
    return b


# Offsets around each root in units of its damping ratio zeta: 0 and +-0.25 * 2^k up to +-1024.
# Near a lightly damped root the response is dominated by its modal term, which varies over a
# distance of order zeta and then decays like 1/distance: points spaced by a factor of two in
# that distance resolve the level crossings of a resonance however high it is. (A factor of
# four missed crossing pairs next to 0.02 % damped array modes in the validation against the
# single-design path; a factor of two found them all.)
_GEOMETRIC = 0.25 * 2.0 ** np.arange(13)
_POLE_OFFSETS = np.concatenate([-_GEOMETRIC[::-1], [0.0], _GEOMETRIC])
# For extrema only the peak or dip itself must be bracketed: +-2 damping ratios suffice.
_PEAK_OFFSETS = np.array([-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0])


def _isolation(md, f_lo_hz):
    lo = TWO_PI * f_lo_hz
    top = max(100.0 * lo, 10.0 * float(np.abs(md.lam).max()))
    w = _grid(np.geomspace(lo, top, 60), _anchor_points(_roots_in_band(md.lam, lo, top, 1.2), _PEAK_OFFSETS), lo, top)
    G = np.abs(md.g_diag_all(w))
    peaks = np.zeros((md.N, 6))
    freqs = np.zeros((md.N, 6))
    for i in range(6):
        val, wv = _extrema_on_grid(w, G[:, :, i], md.channel_evaluator(i), "max")
        peaks[:, i], freqs[:, i] = val, wv / TWO_PI
    return peaks, freqs


def _siso_zeros(A, b, c):
    """Stacked transmission zeros of c (sI - A)^-1 b with D = 0 and relative degree r <= 4:
    eigenvalues of (E - b c A^(r-1) / (c A^(r-1) b)) A (plus r at zero)."""
    N, n = b.shape
    v = c.copy()
    chosen = np.zeros((N, n))
    found = np.zeros(N, bool)
    for _ in range(4):
        s_ = np.einsum("ni,ni->n", v, b)
        ok = ~found & (np.abs(s_) > 1e-10 * np.linalg.norm(v, axis=1) * np.linalg.norm(b, axis=1))
        chosen[ok] = v[ok] / s_[ok, None]
        found |= ok
        v = np.einsum("ni,nij->nj", v, A)
    F = (np.eye(n)[None] - b[:, :, None] * chosen[:, None, :]) @ A
    return np.where(found[:, None], np.linalg.eigvals(F), 0.0)


def _zeros(md, channel):
    """Transmission zeros of the SISO channel G_ii."""
    return _siso_zeros(md.A, md.B[:, :, channel], md.Cz[:, channel, :])


def _torque(md, f_hi_hz):
    hi = TWO_PI * f_hi_hz
    base = np.concatenate([[0.0], np.geomspace(TWO_PI * 1e-4, hi, 80)])
    roots = np.concatenate([md.lam] + [_zeros(md, i) for i in (3, 4, 5)], axis=1)
    w = _grid(base, _anchor_points(_roots_in_band(roots, TWO_PI * 1e-4, hi, 1.2), _PEAK_OFFSETS), 0.0, hi)
    G = np.abs(md.g_diag_all(w))
    dev = np.zeros((md.N, 3))
    fdev = np.zeros((md.N, 3))
    for j, i in enumerate((3, 4, 5)):
        fun = md.channel_evaluator(i)
        gmax, wmax = _extrema_on_grid(w, G[:, :, i], fun, "max")
        gmin, wmin = _extrema_on_grid(w, G[:, :, i], fun, "min")
        up, down = gmax - 1.0, 1.0 - gmin
        dev[:, j] = np.maximum(up, down)
        fdev[:, j] = np.where(up >= down, wmax, wmin) / TWO_PI
    return dev, fdev


def _margins(md, plant, points=80):
    N = md.N
    lo, hi = TWO_PI * 0.02, TWO_PI * 300.0
    # anchors at the plant's poles and at the zeros of every axis's channel: crossings of a
    # lightly damped mode sit by a resonance or by an antiresonance
    roots = np.concatenate([md.lam] + [_plant_zeros(plant, a) for a in range(3)], axis=1)
    w = _grid(np.geomspace(lo, hi, points), _anchor_points(_roots_in_band(roots, lo, hi), _POLE_OFFSETS), lo, hi)
    P = md.plant_grid(w)
    L_all = md.loops_from_plant(P, w)
    gm = np.full((N, 3), np.inf)
    wpc = np.full((N, 3), np.nan)
    pm = np.full((N, 3), np.inf)
    wgc = np.full((N, 3), np.nan)
    bw = np.full((N, 3), np.nan)
    for axis in range(3):
        L = L_all[:, :, axis]
        cache = {}

        def at(rows, ww, axis=axis, cache=cache):
            key = id(rows)
            if key not in cache:
                cache.clear()
                cache[key] = md.gather(rows)
            return md.loop_gathered(cache[key], ww, axis)

        # gain crossovers: log|L| changes sign
        f = np.log(np.abs(L))
        r, a_, b_, fa_, fb_ = _brackets(w, f, lambda rows, ww: np.log(np.abs(at(rows, ww))))
        if len(r):
            fun = lambda ww: np.log(np.abs(at(r, ww)))
            root = _illinois(fun, a_, b_, fa_, fb_)
            ph = np.remainder(np.angle(at(r, root), deg=True), 360.0) - 180.0
            best = np.full(N, np.inf)
            np.minimum.at(best, r, np.abs(ph))
            pick = np.abs(ph) == best[r]
            pm[r[pick], axis] = ph[pick]
            wgc[r[pick], axis] = root[pick] / TWO_PI
        # phase crossovers: Im L changes sign where Re L < 0
        f = L.imag / np.abs(L)

        def im_rows(rows, ww):
            l_ = at(rows, ww)
            return l_.imag / np.abs(l_)

        r, a_, b_, fa_, fb_ = _brackets(w, f, im_rows)
        if len(r):
            root = _illinois(lambda ww: im_rows(r, ww), a_, b_, fa_, fb_)
            Lr = at(r, root)
            keep = (Lr.real < 0) & (np.abs(Lr) < 1)
            mags = np.zeros(N)
            np.maximum.at(mags, r[keep], np.abs(Lr[keep]))
            has = mags > 0
            gm[has, axis] = -20 * np.log10(mags[has])
            pick = keep & (np.abs(Lr) == mags[r])
            wpc[r[pick], axis] = root[pick] / TWO_PI
        # bandwidth: first fall of |L / (1 + L)| below 1/sqrt(2)
        T2 = np.abs(L / (1 + L)) ** 2 - 0.5
        below = T2 < 0
        first = np.argmax(below, axis=1)
        ok = below[np.arange(N), first] & (first > 0)
        r = np.nonzero(ok)[0]
        if len(r):
            k = first[r]
            fun = lambda ww: np.abs(at(r, ww) / (1 + at(r, ww))) ** 2 - 0.5
            root = _illinois(fun, w[r, k - 1], w[r, k], T2[r, k - 1], T2[r, k])
            bw[r, axis] = root / TWO_PI
    return gm, pm, wgc, wpc, bw


def _plant_realisation(md):
    """Stacked plant (A, B, C_theta, C_rate): :func:`vipopt.margins.plant_realisation`."""
    return plant_realisation(md.loop_model, md.M, md.C, md.K, md.U, md.Phi, md.A, md.B, md.Cz)


def _plant_zeros(realisation, axis):
    """Transmission zeros of the rate channel of one axis (plus zeros at 0)."""
    A, B, _Cth, Crt = realisation
    return _siso_zeros(A, B[:, :, axis], Crt[:, axis, :])


def _closed_loop_abscissa(md, realisation):
    """Spectral abscissa with all axes closed; within 1e-9 of the spectral radius it is 0
    (as :meth:`vipopt.margins.AttitudeLoop.spectral_abscissa`)."""
    lam = np.linalg.eigvals(closed_loop_matrix(*realisation, md.kp, md.ki, md.kd))
    a = lam.real.max(axis=1)
    return np.where(np.abs(a) <= 1e-9 * np.abs(lam).max(axis=1), 0.0, a)


def evaluate_batch(base, inputs, chunk=64):
    """Evaluate the requirement set of N designs at once.

    Parameters
    ----------
    base : Design
        Everything that does not vary, and the requirement set.
    inputs : BatchInputs
        The parameters that vary, one row per design.
    chunk : int
        Designs processed together (memory bound).

    Returns
    -------
    BatchResult
    """
    req = base.requirements
    parts = []
    for start in range(0, len(inputs), chunk):
        sl = slice(start, start + chunk)
        sub = BatchInputs(inputs.stiffness_n_per_m[sl], inputs.damping_n_s_per_m[sl],
                          inputs.array_fundamental_hz[sl], inputs.array_damping_ratio[sl],
                          None if inputs.bus_inertia_kg_m2 is None else inputs.bus_inertia_kg_m2[sl])
        md = _Modal(base, sub)
        iso, iso_f = _isolation(md, req.isolation_band_min_hz)
        tq, tq_f = _torque(md, req.torque_band_max_hz)
        plant = _plant_realisation(md)
        gm, pm, wgc, wpc, bw = _margins(md, plant)
        sa = _closed_loop_abscissa(md, plant)
        parts.append((iso, iso_f, tq, tq_f, gm, pm, wgc, wpc, bw, sa))
    iso, iso_f, tq, tq_f, gm, pm, wgc, wpc, bw, sa = [np.concatenate(x) for x in zip(*parts)]
    passed = {}
    for d in req.isolation_directions:
        passed[f"isolation_{d}"] = iso[:, DIRECTIONS.index(d)] <= req.max_transmissibility
    for j, d in enumerate(("rx", "ry", "rz")):
        passed[f"torque_deviation_{d}"] = tq[:, j] <= req.max_torque_deviation
    for j, a in enumerate(AXES):
        passed[f"gain_margin_{a}"] = (gm[:, j] >= req.min_gain_margin_db) & (sa < 0)
    passed["closed_loop_spectral_abscissa"] = sa < 0
    feasible = np.logical_and.reduce(list(passed.values()))
    return BatchResult(iso, iso_f, tq, tq_f, gm, pm, wgc, wpc, bw, sa, feasible, passed)
