"""A KYP certificate that the isolation requirement holds over the whole band.

The generalized KYP lemma (Iwasaki and Hara, IEEE TAC 50(1), 2005, Theorem 1) states that
|G(jw)| <= gamma for all |w| >= w_h if and only if there are symmetric P and Q >= 0 with

    [A B; I 0]^T [[Q, P], [P, -w_h^2 Q]] [A B; I 0] + [C D; 0 I]^T diag(1, -gamma^2) [C D; 0 I] <= 0

(the high-frequency form Psi = [[1, 0], [0, -w_h^2]]). vipopt scales frequency by w_h first (so
the band is |w| >= 1), balances the realisation, solves the LMI with cvxpy for the smallest
gamma^2, and then re-verifies the certificate in float64: with P and Q from the solver, the
leading block of the LMI must be negative definite and Q positive semidefinite, and the bound
reported is the Schur-complement value of gamma, so it holds for that P and Q exactly as
computed, not only to the solver's tolerance.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .design import DIRECTIONS

__all__ = ["Certificate", "certify_band", "certify_design"]


@dataclass(frozen=True)
class Certificate:
    """Certified bound on one channel over |w| >= w_h.

    Attributes
    ----------
    direction : str
    certified_bound : float
        gamma with |G_ii(jw)| <= gamma proven for all f >= band edge; inf if not certified.
    exact_peak : float
        Band peak from the Hamiltonian level sets, for comparison (certified_bound >= it).
    limit : float
        The requirement (0.1).
    proves_requirement : bool
        certified_bound <= limit.
    status : str
        Solver status, or why the certificate failed verification.
    solve_time_s : float
    """

    direction: str
    certified_bound: float
    exact_peak: float
    limit: float
    proves_requirement: bool
    status: str
    solve_time_s: float

    def __repr__(self):
        return (f"Certificate({self.direction}: |G| <= {self.certified_bound:.6g} proved for the band, "
                f"limit {self.limit:g}, {'proves' if self.proves_requirement else 'does NOT prove'} it)")

    def to_json_dict(self):
        """Every field; an infinite bound as None."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}

    def frame(self):
        """One row with every field (``certified_bound``, ``exact_peak``, ``limit``, ...)."""
        import pandas as pd

        return pd.DataFrame([self.__dict__])


def _lmi_blocks(A, B):
    n, m = B.shape
    X = np.hstack([A, B])
    Y = np.hstack([np.eye(n), np.zeros((n, m))])
    return X, Y


def _verify(A, B, C, P, Q):
    """Smallest gamma^2 for which the LMI holds with these P and Q (inf if none), in float64."""
    X, Y = _lmi_blocks(A, B)
    n = A.shape[0]
    F0 = X.T @ Q @ X + X.T @ P @ Y + Y.T @ P @ X - Y.T @ Q @ Y
    F0[:n, :n] += C.T @ C
    F0 = 0.5 * (F0 + F0.T)
    q_min = float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())
    F11 = F0[:n, :n]
    e11 = np.linalg.eigvalsh(F11)
    if q_min < -1e-12 * max(1.0, np.abs(Q).max()) or e11.max() >= 0:
        return math.inf
    F12 = F0[:n, n:]
    schur = F0[n:, n:] - F12.T @ np.linalg.solve(F11, F12)
    return float(np.linalg.eigvalsh(0.5 * (schur + schur.T)).max())


def certify_band(A, B, C, omega_h_rad_s, scale=1.0, solver=None):
    """Smallest gamma certified by the generalized KYP lemma for |w| >= omega_h (SISO, D = 0).

    Parameters
    ----------
    A, B, C : ndarray
        Realisation, B of shape (n, 1), C of shape (1, n).
    omega_h_rad_s : float
        Band edge (rad/s).
    scale : float
        Expected size of the peak; the output is divided by it so that gamma is of order one.
    solver : str, optional
        cvxpy solver name (default: Clarabel if installed).

    Returns
    -------
    gamma : float
        Certified bound (inf when the solve or its verification fails).
    status : str
    """
    import cvxpy as cp

    As, Bs = A / omega_h_rad_s, B / omega_h_rad_s
    _, (s, _p) = scipy.linalg.matrix_balance(As, permute=False, separate=True)
    As = As / s[:, None] * s[None, :]
    Bs = Bs / s[:, None]
    Cs = C * s[None, :] / scale
    nb, nc = np.linalg.norm(Bs), np.linalg.norm(Cs)
    Bs, Cs = Bs * math.sqrt(nc / nb), Cs / math.sqrt(nc / nb)
    n = As.shape[0]
    X, Y = _lmi_blocks(As, Bs)
    P = cp.Variable((n, n), symmetric=True)
    Q = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    theta = np.zeros((n + 1, n + 1))
    theta[:n, :n] = Cs.T @ Cs
    e = np.zeros((n + 1, n + 1))
    e[n, n] = 1.0
    F = X.T @ Q @ X + X.T @ P @ Y + Y.T @ P @ X - Y.T @ Q @ Y + theta - t * e
    # a small margin keeps the solution strictly inside the cone, so that the float64
    # verification below (which needs a negative definite leading block) succeeds
    delta = 1e-6
    prob = cp.Problem(cp.Minimize(t), [0.5 * (F + F.T) << -delta * np.eye(n + 1), Q >> delta * np.eye(n)])
    if solver is None and "CLARABEL" in cp.installed_solvers():
        solver = "CLARABEL"
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        return math.inf, f"solver error: {exc}"
    if P.value is None or Q.value is None:
        return math.inf, str(prob.status)
    t_cert = _verify(As, Bs, Cs, P.value, Q.value)
    if not math.isfinite(t_cert) or t_cert < 0:
        return math.inf, f"{prob.status}; not verified in float64"
    return math.sqrt(t_cert) * scale, str(prob.status)


def certify_design(design, directions=None):
    """Certificates of the isolation requirement for every (or the given) direction.

    Returns
    -------
    list of Certificate
    """
    from .analysis import isolation_peaks
    from .structure import build_model

    model = build_model(design)
    A, B, C, _ = model.flexible_state_space()
    req = design.requirements
    directions = req.isolation_directions if directions is None else directions
    peaks = isolation_peaks(model, req.isolation_band_min_hz, directions)
    out = []
    for d in directions:
        i = DIRECTIONS.index(d)
        t0 = time.perf_counter()
        gamma, status = certify_band(A, B[:, [i]], C[[i], :], 2 * math.pi * req.isolation_band_min_hz,
                                     scale=max(peaks[d].transmissibility, 1e-12))
        out.append(Certificate(d, gamma, peaks[d].transmissibility, req.max_transmissibility,
                               bool(gamma <= req.max_transmissibility), status, time.perf_counter() - t0))
    return out
