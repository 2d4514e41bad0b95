"""Seeded random lightly damped SISO systems for the KYP certificate, with their exact band peaks.

Used by ``tests/test_certify.py`` and ``benchmarks/bench_certify.py``. System ``k`` of
:func:`resonant_systems` is always the same (seed ``SEED + k``):

- order 2 to 24: ``n // 2`` lightly damped modes and, for an odd order, one real pole;
- damping ratios log-uniform in [1e-5, 1e-1], natural frequencies log-uniform in
  [0.2, 5] w_h (straddling the band edge w_h = 2 pi 100 rad/s), one mode always inside the
  band (1.05 to 3 w_h) with the smallest damping ratio of the system;
- B, C with standard normal entries (D = 0), each mode in its second-order form
  [[0, 1], [-w^2, -2 z w]], and the whole realisation put through a random orthogonal similarity
  so that A is dense and nothing is diagonal to start with.

The exact peak over |w| >= w_h comes from vipopt's Hamiltonian level-set routine
(:func:`vipopt.bandpeak.band_extremum`) with a direct-solve gain, and is cross-checked against a
dense grid of direct solves near every resonance in the band and on a logarithmic grid.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from vipopt.bandpeak import band_extremum

SEED = 20240512
W_H = 2 * math.pi * 100.0
# the order of each of the 25 systems: both ends, the order-3 case, and a spread in between
ORDERS = (3, 2, 24, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)


@dataclass(frozen=True)
class ResonantSystem:
    """One test system.

    Attributes
    ----------
    index : int
    A, B, C : ndarray
        Realisation, B of shape (n, 1), C of shape (1, n), D = 0.
    omega_h_rad_s : float
        Band edge.
    min_damping : float
        Smallest damping ratio of its modes.
    exact_peak : float
        max |G(jw)| over |w| >= w_h (level-set value, relative accuracy 1e-9).
    grid_peak : float
        The same maximum on a dense frequency grid (a lower bound, for the cross-check).
    """

    index: int
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    omega_h_rad_s: float
    min_damping: float
    exact_peak: float
    grid_peak: float

    @property
    def order(self):
        return self.A.shape[0]


def gain(A, B, C, w):
    """|C (j w I - A)^-1 B| at each angular frequency in w, by a direct solve."""
    n = A.shape[0]
    out = np.empty(len(w))
    for k, wk in enumerate(np.atleast_1d(w)):
        out[k] = abs((C @ np.linalg.solve(1j * wk * np.eye(n) - A, B))[0, 0])
    return out


@functools.lru_cache(maxsize=None)
def make_system(index, order=None, min_damping=None):
    """System ``index`` (seed SEED + index); ``order`` and ``min_damping`` override the draw."""
    rng = np.random.default_rng(SEED + index)
    n = ORDERS[index % len(ORDERS)] if order is None else order
    modes = n // 2
    zeta = 10.0 ** rng.uniform(-5.0, -1.0, modes)
    wn = W_H * 10.0 ** rng.uniform(math.log10(0.2), math.log10(5.0), modes)
    # one mode in the band, with the smallest damping of the system
    k = int(rng.integers(modes))
    wn[k] = W_H * rng.uniform(1.05, 3.0)
    zeta[k] = zeta.min() if min_damping is None else min_damping
    if min_damping is None and index % 5 == 0:
        zeta[k] = 1e-5  # every fifth system has the extreme damping in the band
    A = np.zeros((n, n))
    for j in range(modes):
        A[2 * j:2 * j + 2, 2 * j:2 * j + 2] = [[0.0, wn[j]], [-wn[j], -2.0 * zeta[j] * wn[j]]]
    if n % 2:
        A[-1, -1] = -W_H * 10.0 ** rng.uniform(-1.0, 1.0)
    B = rng.standard_normal((n, 1)) * W_H
    C = rng.standard_normal((1, n))
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A, B, C = U @ A @ U.T, U @ B, C @ U.T
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    peak = band_extremum(A, B, C, lambda w: gain(A, B, C, w), W_H, np.inf, kind="max").value
    # dense grid: 4001 points over +-20 half-power widths of every resonance in the band, and a
    # logarithmic grid from the band edge to 100 times the highest mode
    grid = [np.geomspace(W_H, 100 * np.abs(lam).max(initial=W_H), 4000)]
    for p in lam:
        z = -p.real / abs(p)
        grid.append(abs(p.imag) * (1.0 + z * np.linspace(-20.0, 20.0, 4001)))
    grid = np.concatenate(grid)
    grid = grid[grid >= W_H]
    grid_peak = float(gain(A, B, C, grid).max())
    return ResonantSystem(index, A, B, C, W_H, float(zeta.min()), float(peak), grid_peak)


def resonant_systems(count=25):
    """The first ``count`` systems."""
    return [make_system(k) for k in range(count)]
