"""Exact extrema of a frequency response over a band, by Hamiltonian level sets.

For G(s) = C (sI - A)^-1 B with D = 0, gamma > 0 is a singular value of G(jw) exactly when jw is
an eigenvalue of the Hamiltonian

    H(gamma) = [[A, B B^T / gamma], [-C^T C / gamma, -A^T]].

The level-set iteration (Boyd-Balakrishnan, Bruinsma-Steinbuch) alternates between a lower bound
attained at a frequency and the crossings of the level just above it, evaluated at the midpoints
of the intervals they bound. It stops when no crossing of gamma (1 + 2 rtol) lies in the band, so
the returned value is within a relative 2 rtol of the true peak. The minimum is found the same
way with levels just below the current best. Magnitudes are always evaluated by a direct solve;
the Hamiltonian only proposes frequencies, so a spurious eigenvalue can cost time but never
accuracy.

References
----------
N. A. Bruinsma and M. Steinbuch, "A fast algorithm to compute the H-infinity norm of a transfer
function matrix", Systems & Control Letters 14 (1990) 287-293.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["BandExtremum", "band_extremum"]


@dataclass(frozen=True)
class BandExtremum:
    """Largest or smallest gain over a band.

    Attributes
    ----------
    value : float
        Attained gain (lower bound for a maximum, upper bound for a minimum).
    omega_rad_s : float
        Frequency where it is attained (rad/s).
    bound : float
        Level proven not to be crossed: the true extremum lies between value and bound.
    iterations : int
    """

    value: float
    omega_rad_s: float
    bound: float
    iterations: int


def _scaled_realisation(A, B, C):
    poles = np.linalg.eigvals(A)
    mags = np.abs(poles[np.abs(poles) > 0])
    w0 = float(np.exp(np.mean(np.log(mags)))) if len(mags) else 1.0
    As, Bs = A / w0, B / w0
    _, (scale, _perm) = scipy.linalg.matrix_balance(As, permute=False, separate=True)
    As = As * (1.0 / scale)[:, None] * scale[None, :]
    Bs = Bs / scale[:, None]
    Cs = C * scale[None, :]
    nb, nc = np.linalg.norm(Bs), np.linalg.norm(Cs)
    if nb > 0 and nc > 0:
        alpha = np.sqrt(nc / nb)
        Bs, Cs = Bs * alpha, Cs / alpha
    return As, Bs, Cs, w0, poles


def _crossings(As, Bs, Cs, gamma, lo, hi):
    n = As.shape[0]
    H = np.block([[As, Bs @ Bs.T / gamma], [-Cs.T @ Cs / gamma, -As.T]])
    ev = np.linalg.eigvals(H)
    tol = 1e-6 * np.maximum(np.abs(ev), 1.0) + 1e-12 * np.linalg.norm(H, 1)
    w = np.abs(ev[np.abs(ev.real) <= tol].imag)
    return np.sort(w[(w >= lo) & (w <= hi)])


def band_extremum(A, B, C, gain, omega_lo_rad_s, omega_hi_rad_s=np.inf, kind="max", rtol=1e-9,
                  max_iter=60):
    """Largest (or smallest) of gain(w) = sigma(G(jw)) over [w_lo, w_hi].

    Parameters
    ----------
    A, B, C : ndarray
        Realisation of G with D = 0.
    gain : callable
        Maps an array of angular frequencies (rad/s) to gains, evaluated exactly (direct
        solve); sigma_max of G for kind="max", the SISO magnitude for kind="min".
    omega_lo_rad_s, omega_hi_rad_s : float
        Band edges (rad/s); omega_hi_rad_s may be inf.
    kind : {"max", "min"}
    rtol : float
        Relative tolerance on the extremum.

    Returns
    -------
    BandExtremum
        ``value`` is inf, at the pole's frequency, when an undamped pole lies in the band.
    """
    lo, hi = float(omega_lo_rad_s), float(omega_hi_rad_s)
    As, Bs, Cs, w0, poles = _scaled_realisation(A, B, C)
    undamped = [p for p in poles if abs(p.real) <= 1e-13 * abs(p) and lo <= abs(p.imag) <= hi and abs(p) > 0]
    if undamped and kind == "max":
        w = abs(undamped[0].imag)
        return BandExtremum(np.inf, w, np.inf, 0)
    # Candidates: band edges, every pole's damped frequency with points a few half-power
    # widths either side, and a coarse logarithmic grid.
    cand = [lo] + ([hi] if np.isfinite(hi) else [])
    for p in poles:
        wd, zeta = abs(p.imag), -p.real / abs(p) if abs(p) > 0 else 0.0
        if wd > 0:
            cand += list(wd * (1.0 + zeta * np.array([-2.0, -1.0, 0.0, 1.0, 2.0])))
    top = hi if np.isfinite(hi) else 10.0 * max(lo, np.abs(poles).max(initial=1.0))
    cand += list(np.geomspace(max(lo, 1e-3 * top, 1e-9), top, 60))
    cand = np.array([w for w in cand if lo <= w <= hi])
    g = gain(cand)
    k = int(np.argmax(g) if kind == "max" else np.argmin(g))
    best, w_best = float(g[k]), float(cand[k])
    sign = 1.0 if kind == "max" else -1.0
    it = 0
    while it < max_iter:
        it += 1
        level = best * (1.0 + sign * 2.0 * rtol)
        if level <= 0:
            return BandExtremum(best, w_best, 0.0, it)
        ws = _crossings(As, Bs, Cs, level, lo / w0, hi / w0) * w0
        if len(ws) == 0:
            break
        edges = np.unique(np.concatenate([[lo], ws, [hi] if np.isfinite(hi) else [2.0 * ws[-1] + 1.0]]))
        mids = 0.5 * (edges[:-1] + edges[1:])
        gm = gain(mids)
        k = int(np.argmax(gm) if kind == "max" else np.argmin(gm))
        if sign * (gm[k] - best) <= 0:
            break
        best, w_best = float(gm[k]), float(mids[k])
    return BandExtremum(best, w_best, best * (1.0 + sign * 2.0 * rtol), it)
