"""A KYP certificate that the isolation requirement holds over the whole band.

The generalized KYP lemma (Iwasaki and Hara, IEEE TAC 50(1), 2005, Theorem 1) states that
|G(jw)| <= gamma for all |w| >= w_h if and only if there are symmetric P and Q >= 0 with

    [A B; I 0]^T [[Q, P], [P, -w_h^2 Q]] [A B; I 0] + [C D; 0 I]^T diag(1, -gamma^2) [C D; 0 I] <= 0

(the high-frequency form Psi = [[1, 0], [0, -w_h^2]]); a strict inequality with Q > 0 gives the
bound for the realisation it is checked on. :func:`certify_band` scales the realisation by
powers of two (frequency by about w_h, states by a diagonal balance, output by about the peak),
which changes no digit of its transfer function, and solves the LMI with cvxpy (Clarabel) in a
real modal form of it, where a mode of damping 1e-5 is as well conditioned as a well damped one:
first for the smallest gamma^2, then, if that certificate does not pass the check or is not
tight, by bisection over gamma = peak (1 + eps) with feasibility problems that maximise their
margin. Every candidate P, Q is re-checked in float64 (``_certified_level``): Q and minus the
LMI must be positive definite by more than a componentwise bound on the rounding of forming
them, and the bound reported is the Schur-complement value of gamma raised until that check
passes, so it holds for those P and Q as computed, not only to the solver's tolerance. The
check is made on the power-of-two scaled original (P and Q mapped back by the modal congruence)
when that passes, otherwise on the modal realisation, which is a similarity transform of it
computed in float64 (see :func:`certify_band`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .design import DIRECTIONS

__all__ = ["BandCertificate", "Certificate", "certify_band", "certify_design"]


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


_EPS = float(np.finfo(float).eps)


def _pow2(x):
    """The power of two nearest to x > 0: scaling by it is exact in floating point."""
    return math.ldexp(1.0, int(round(math.log2(x))))


def _one_line(text, limit=160):
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


@dataclass(frozen=True)
class BandCertificate:
    """The objects of a KYP certificate that passed the float64 check.

    With X = [A B], Y = [I 0] and Pi = diag(C^T C, -gamma_sq), the check proved (Iwasaki and
    Hara 2005, Theorem 1, high-frequency form Psi = [[1, 0], [0, -band_edge_sq]])

        X^T Q X + X^T P Y + Y^T P X - band_edge_sq Y^T Q Y + Pi < 0,    Q > 0,

    so |C (jw I - A)^-1 B| <= sqrt(gamma_sq) for all w^2 >= band_edge_sq.

    Attributes
    ----------
    A, B, C : ndarray
        The verification realisation: the caller's, scaled by powers of two only (frequency by
        ``freq_scale``, states by a diagonal balance, input and output by ``output_scale``), so
        that C (sI - A)^-1 B = G(freq_scale s) / output_scale exactly, with no rounding.
    P, Q : ndarray
        Symmetric, as checked.
    band_edge_sq : float
        (w_h / freq_scale)^2 rounded down (a larger band, so still a proof for |w| >= w_h).
    gamma_sq : float
        The proved level; the bound returned is sqrt(gamma_sq) * output_scale rounded up.
    freq_scale, output_scale : float
        Powers of two.
    realisation : {"original", "modal"}
        Which realisation was checked: the power-of-two scaled original, or the modal one of
        :func:`_modal_form` (a similarity transform of it computed in float64).
    tf_mismatch : float
        For the modal one, the largest relative difference between its |G(jw)| and the
        original's, measured at the band edge, the in-band resonances and a logarithmic grid.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    band_edge_sq: float
    gamma_sq: float
    freq_scale: float
    output_scale: float
    realisation: str = "original"
    tf_mismatch: float = 0.0

    @property
    def bound(self):
        """sqrt(gamma_sq) * output_scale rounded up: the bound on |G(jw)| for |w| >= w_h.

        For the modal realisation it is raised by a relative 10 ``tf_mismatch`` as well, an
        allowance (measured, not proved) for its transfer function's rounding-level difference
        from the original's.
        """
        allowance = 1.0 + 10.0 * self.tf_mismatch
        return float(np.nextafter(math.sqrt(self.gamma_sq) * allowance, math.inf)) * self.output_scale


def _lmi_blocks(A, B):
    n, m = B.shape
    X = np.hstack([A, B])
    Y = np.hstack([np.eye(n), np.zeros((n, m))])
    return X, Y


def _lmi(A, B, C, P, Q, w2, g2):
    """F(P, Q, gamma^2) of Theorem 1 in float64, and a componentwise bound on its rounding error.

    The error bound is the standard one for matrix products, |fl(XY) - XY| <= k eps |X| |Y| with
    k the inner dimension (Higham, Accuracy and Stability of Numerical Algorithms, Sect. 3.5),
    applied to every term with a factor of two to spare.
    """
    X, Y = _lmi_blocks(A, B)
    n = A.shape[0]
    F = X.T @ Q @ X + X.T @ P @ Y + Y.T @ P @ X - w2 * (Y.T @ Q @ Y)
    F[:n, :n] += C.T @ C
    F[n:, n:] -= g2 * np.eye(B.shape[1])
    F = 0.5 * (F + F.T)
    aX, aY, aP, aQ = np.abs(X), np.abs(Y), np.abs(P), np.abs(Q)
    E = aX.T @ aQ @ aX + aX.T @ aP @ aY + aY.T @ aP @ aX + w2 * (aY.T @ aQ @ aY)
    E[:n, :n] += np.abs(C).T @ np.abs(C)
    E[n:, n:] += g2 * np.eye(B.shape[1])
    return F, 2.0 * (2 * F.shape[0] + 8) * _EPS * E


def _definite(M, E=None):
    """True when M - Delta is positive definite for every symmetric |Delta| <= E, in float64.

    M is first scaled to unit diagonal by powers of two (an exact congruence); then the smallest
    eigenvalue from eigvalsh, whose error is at most a small multiple of eps ||M|| (backward
    stability of the symmetric eigensolver), must exceed ||E||_F plus 10 N eps ||M||_F.
    """
    d = np.diag(M)
    if not np.all(np.isfinite(M)) or np.any(d <= 0):
        return False
    s = np.array([_pow2(1.0 / math.sqrt(v)) for v in d])
    Ms = s[:, None] * M * s[None, :]
    tol = 10.0 * M.shape[0] * _EPS * np.linalg.norm(Ms)
    if E is not None:
        tol += np.linalg.norm(s[:, None] * E * s[None, :])
    return bool(np.linalg.eigvalsh(Ms).min() > tol)


def _certified_level(real, P, Q):
    """Smallest gamma^2 proved by the float64 check with these P and Q, or (inf, why not).

    The Schur complement of the leading block gives the level at which the LMI becomes singular;
    the level checked is that value raised by a relative 1e-12, 1e-10, ..., 1e-2 until the whole
    LMI passes :func:`_definite` with its rounding bound.
    """
    A, B, C, w2 = real["A"], real["B"], real["C"], real["w2"]
    n = A.shape[0]
    P, Q = 0.5 * (P + P.T), 0.5 * (Q + Q.T)
    if not _definite(Q):
        # the solver's Q may sit on the boundary of the cone to its tolerance: shift it inside by a
        # relative 1e-10 at most (Q enters the LMI as (A B)^T Q (A B) - w2 (I 0)^T Q (I 0), so a
        # small shift costs little margin) and check the shifted Q below like any other
        q = np.linalg.eigvalsh(Q)
        if q[-1] > 0 and -q[0] <= 1e-10 * q[-1]:
            Q = Q + (max(0.0, -q[0]) + 1e-10 * q[-1]) * np.eye(n)
        if not _definite(Q):
            return math.inf, P, Q, "not verified in float64: Q not positive definite"
    F0, E0 = _lmi(A, B, C, P, Q, w2, 0.0)
    if not _definite(-F0[:n, :n], E0[:n, :n]):
        return math.inf, P, Q, "not verified in float64: leading block not negative definite"
    F12 = F0[:n, n:]
    schur = float(F0[n, n] - F12[:, 0] @ np.linalg.solve(F0[:n, :n], F12[:, 0]))
    base = max(schur, 1e-300)
    for eta in (1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2):
        g2 = base * (1.0 + eta)
        F, E = _lmi(A, B, C, P, Q, w2, g2)
        if _definite(-F, E):
            return g2, P, Q, ""
    return math.inf, P, Q, ("not verified in float64: LMI not negative definite within the rounding bound "
                            "at 1.01 x its Schur-complement level")


def _verification_realisation(A, B, C, omega_h_rad_s, scale):
    """The caller's realisation scaled by powers of two only: its transfer function is exact."""
    fs, cs = _pow2(omega_h_rad_s), _pow2(scale)
    Av, Bv, Cv = A / fs, B / fs, C / cs
    _, (d, _p) = scipy.linalg.matrix_balance(Av, permute=False, separate=True)
    if not np.all(np.frexp(d)[0] == 0.5):  # LAPACK's balancing uses powers of two; insist on it
        d = np.ones_like(d)
    Av = Av / d[:, None] * d[None, :]
    Bv, Cv = Bv / d[:, None], Cv * d[None, :]
    nb, nc = np.linalg.norm(Bv), np.linalg.norm(Cv)
    if nb > 0 and nc > 0:
        alpha = _pow2(math.sqrt(nc / nb))
        Bv, Cv = Bv * alpha, Cv / alpha
    wbar = omega_h_rad_s / fs
    w2 = float(np.nextafter(wbar * wbar, 0.0))
    return {"A": Av, "B": Bv, "C": Cv, "w2": w2, "wbar": wbar, "fs": fs, "cs": cs}


def _modal_form(A, B, C, w2, max_cond=1e8):
    """Real modal realisation of (A, B, C), computed as a similarity transform.

    Returns a dict like :func:`_verification_realisation`'s with A, B, C replaced by
    S^-1 V^-1 A V S, S^-1 V^-1 B and C V S, and the transformation T = V S; or None when A is not
    diagonalisable with a real eigenvector matrix of condition below max_cond.

    V holds the real and imaginary parts of the eigenvectors, so that V^-1 A V is block diagonal
    with blocks [[sigma, omega], [-omega, sigma]] and real poles, up to rounding. Any rotation
    commutes with such a block, so each mode's two columns are rotated to put its input on its
    first state. S is diagonal, a power of two per mode, near the mode's largest state amplitude
    over the band, max_{w^2 >= w2} |(jw I - A_k)^-1 B_k|: a mode of damping 1e-5 inside the band
    then enters the LMI with entries of the same order as a well damped one.

    The matrices are formed from V and the caller's matrices (a solve and a product in float64),
    not from the eigenvalues, so the eigensolver's error does not enter; the power-of-two S is
    exact. Their transfer function therefore equals the caller's to the rounding of one
    similarity transform by V (relative error of order n eps cond(V)).
    """
    lam, W = np.linalg.eig(A)
    cols, sizes = [], []
    for k, p in enumerate(lam):
        if p.imag > 0:
            cols += [W[:, k].real, W[:, k].imag]
            sizes.append(2)
        elif p.imag == 0:
            cols.append(W[:, k].real)
            sizes.append(1)
    n = A.shape[0]
    if len(cols) != n:
        return None
    V = np.column_stack(cols)
    cond = np.linalg.cond(V)
    if not (np.isfinite(cond) and cond <= max_cond):
        return None
    # rotate each 2x2 block so that its input is on the first state
    b0 = np.linalg.solve(V, B)[:, 0]
    i = 0
    for k in sizes:
        if k == 2:
            beta = math.hypot(b0[i], b0[i + 1])
            if beta > 0:
                R = np.array([[b0[i], -b0[i + 1]], [b0[i + 1], b0[i]]]) / beta
                V[:, i:i + 2] = V[:, i:i + 2] @ R
        i += k
    Am = np.linalg.solve(V, A @ V)
    Bm = np.linalg.solve(V, B)
    Cm = C @ V
    wb = math.sqrt(w2)
    s = np.ones(n)
    i, amp = 0, []
    for k in sizes:
        beta = float(np.linalg.norm(Bm[i:i + k, 0]))
        if k == 2:
            sig = 0.5 * (Am[i, i] + Am[i + 1, i + 1])
            om = 0.5 * abs(Am[i, i + 1] - Am[i + 1, i])
            ws = np.array([wb, max(om, wb)])
            a = beta * float(np.sqrt(0.5 * (1 / (sig ** 2 + (ws - om) ** 2) + 1 / (sig ** 2 + (ws + om) ** 2))).max())
        else:
            a = beta / math.sqrt(w2 + Am[i, i] ** 2)
        amp.append(a)
        i += k
    top = max(amp)
    i = 0
    for k, a in zip(sizes, amp):
        s[i:i + k] = _pow2(a if a > 1e-12 * top and math.isfinite(a) else max(top, 1.0))
        i += k
    Am = Am / s[:, None] * s[None, :]
    Bm = Bm / s[:, None]
    Cm = Cm * s[None, :]
    # the block-diagonal part, for the solver only: a sparse LMI solves much faster, and the check
    # is made with the full matrices
    mask = scipy.linalg.block_diag(*[np.ones((k, k)) for k in sizes]).astype(bool)
    sparse = np.where(mask, Am, 0.0)
    Bs = Bm.copy()
    i = 0
    for k in sizes:
        if k == 2:
            Bs[i + 1] = 0.0
        i += k
    return {"A": Am, "B": Bm, "C": Cm, "T": V * s[None, :], "cond": float(cond), "A_solve": sparse, "B_solve": Bs}


def _tf_mismatch(ra, rb, omegas):
    """Largest relative difference of two realisations' |G(jw)| over the given frequencies."""
    worst = 0.0
    for w in omegas:
        g = []
        for r in (ra, rb):
            n = r["A"].shape[0]
            g.append((r["C"] @ np.linalg.solve(1j * w * np.eye(n) - r["A"], r["B"]))[0, 0])
        worst = max(worst, abs(g[0] - g[1]) / max(abs(g[1]), 1e-300))
    return float(worst)


class _Lmi:
    """The LMI of Theorem 1 in cvxpy, for one realisation: minimum gamma^2, and feasibility."""

    def __init__(self, A, B, C, w2, solver, delta=1e-9, q_share=1e-4):
        import cvxpy as cp

        self.cp = cp
        n = A.shape[0]
        X, Y = _lmi_blocks(A, B)
        self.P = cp.Variable((n, n), symmetric=True)
        self.Q = cp.Variable((n, n), symmetric=True)
        theta = np.zeros((n + 1, n + 1))
        theta[:n, :n] = C.T @ C
        e = np.zeros((n + 1, n + 1))
        e[n, n] = 1.0
        P, Q = self.P, self.Q
        F = X.T @ Q @ X + X.T @ P @ Y + Y.T @ P @ X - w2 * (Y.T @ Q @ Y) + theta
        F = 0.5 * (F + F.T)
        eye1, eye = np.eye(n + 1), np.eye(n)
        self.g2 = cp.Variable()
        # minimum gamma^2 with a small margin that keeps the solution strictly inside the cone
        self.minimum = cp.Problem(cp.Minimize(self.g2), [F - self.g2 * e << -delta * eye1, Q >> delta * eye])
        # feasibility at a given gamma^2: the largest margin t (bounded because F_22 <= -t). Q gets a
        # much smaller share of the margin: a mode above the band edge needs Q small, and a margin
        # on Q as large as on F would make the problem look infeasible
        self.level = cp.Parameter(nonneg=True)
        self.t = cp.Variable()
        self.feasible = cp.Problem(cp.Maximize(self.t),
                                   [F - self.level * e + self.t * eye1 << 0, Q >> q_share * self.t * eye])
        if solver is None and "CLARABEL" in cp.installed_solvers():
            solver = "CLARABEL"
        self.solver = solver
        # tighter than Clarabel's defaults (1e-8): the margins of a lightly damped mode are small
        self.options = ({"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 400}
                        if solver == "CLARABEL" else {})

    def solve(self, problem):
        """(P, Q, status) or (None, None, why)."""
        cp = self.cp
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status says so, and the check decides
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=self.solver, **self.options)
        except cp.error.SolverError as exc:
            return None, None, "solver error: " + _one_line(exc)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return None, None, "solver error: " + _one_line(f"{type(exc).__name__}: {exc}")
        if self.P.value is None or self.Q.value is None:
            return None, None, f"solver status {problem.status}"
        return self.P.value, self.Q.value, str(problem.status)


def _band_peak(real):
    """Exact peak of the verification realisation over the band (a target for the search only)."""
    from .bandpeak import band_extremum

    A, B, C = real["A"], real["B"], real["C"]
    n = A.shape[0]

    def gain(w):
        return np.array([abs((C @ np.linalg.solve(1j * wk * np.eye(n) - A, B))[0, 0]) for wk in w])

    return float(band_extremum(A, B, C, gain, real["wbar"], np.inf, kind="max").value)


def certify_band(A, B, C, omega_h_rad_s, scale=1.0, solver=None, *, peak=None, modal=True, rtol=1e-6,
                 time_limit_s=25.0, return_certificate=False):
    """Smallest gamma certified by the generalized KYP lemma for |w| >= omega_h (SISO, D = 0).

    The certificate is that of Iwasaki and Hara (2005), Theorem 1, with the high-frequency
    Psi = [[1, 0], [0, -w_h^2]]: symmetric P and Q > 0 with

        [A B; I 0]^T [[Q, P], [P, -w_h^2 Q]] [A B; I 0] + diag(C^T C, -gamma^2) < 0.

    Three realisations of the same transfer function are involved:

    1. the verification realisation: the caller's (A, B, C) scaled by powers of two only
       (frequency by 2^k ~ w_h, states by LAPACK's diagonal balance, input and output by
       2^j ~ scale), so its transfer function is G(2^k s) / 2^j with no rounding at all;
    2. a real modal form of it, x = T z with T the real and imaginary parts of the eigenvectors,
       each 2x2 mode block [[sigma, omega], [-omega, sigma]] rotated to put its input on its
       first state and scaled to unit state amplitude over the band. A lightly damped mode is
       then as well conditioned in the LMI as a well damped one; Clarabel solves there;
    3. back again: the solver's P_m, Q_m are mapped to P = T^-T P_m T^-1, Q = T^-T Q_m T^-1 (the
       congruence that takes the LMI of z to that of x), and the float64 check is done on the
       verification realisation with those P and Q. The modal form is therefore only a
       preconditioner: rounding in T or in the eigenvalues can cost margin, never validity.

    The check (``_certified_level``) forms the LMI in float64 with a componentwise bound on its
    rounding error and requires Q and minus the LMI to be positive definite by more than that
    bound (eigvalsh after an exact diagonal scaling). Q is checked alone, then the leading n x n
    block; the level reported is the Schur-complement value of gamma^2 for those P and Q, raised
    until the whole LMI passes.

    The search: first the minimum of gamma^2 (with a 1e-9 margin); if its certificate is not
    within rtol of the exact band peak (:func:`vipopt.bandpeak.band_extremum`, used only as a
    target), a bisection over gamma = peak (1 + eps), eps in 1e-8 ... 10, each a feasibility
    LMI that maximises its margin; every candidate is checked and the smallest proved gamma is
    returned.

    Parameters
    ----------
    A, B, C : ndarray
        Realisation, B of shape (n, 1), C of shape (1, n).
    omega_h_rad_s : float
        Band edge (rad/s).
    scale : float
        Expected size of the peak; the output is divided by the nearest power of two.
    solver : str, optional
        cvxpy solver name (default: Clarabel if installed).
    peak : float, optional
        Exact band peak if already known (computed otherwise); a target, not part of the proof.
    modal : bool
        Solve in the modal form (default); False solves in the verification realisation.
    rtol : float
        The minimum-gamma certificate is accepted when within this of the exact peak.
    time_limit_s : float
        No new bisection step starts after this.
    return_certificate : bool
        Also return the :class:`BandCertificate` (None when nothing was proved).

    Returns
    -------
    gamma : float
        Certified bound (inf when no certificate passed the float64 check).
    status : str
        One line: how the bound was proved, or why it was not.
    certificate : BandCertificate
        Only with ``return_certificate``.
    """
    t0 = time.perf_counter()
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape != (n, 1) or C.shape != (1, n):
        raise ValueError(f"certify_band needs A (n, n), B (n, 1), C (1, n); got {A.shape}, {B.shape}, {C.shape}")
    if not (omega_h_rad_s > 0 and math.isfinite(omega_h_rad_s)):
        raise ValueError(f"band edge must be positive and finite, got {omega_h_rad_s}")
    scale = scale if (scale > 0 and math.isfinite(scale)) else 1.0

    def done(status, cert=None):
        gamma = cert.bound if cert is not None else math.inf
        return (gamma, status, cert) if return_certificate else (gamma, status)

    if not np.all(np.isfinite(A)) or not np.all(np.isfinite(B)) or not np.all(np.isfinite(C)):
        return done("no certificate: the realisation has non-finite entries")
    real = _verification_realisation(A, B, C, omega_h_rad_s, scale)
    target = _band_peak(real) if peak is None else peak / real["cs"]
    if not math.isfinite(target):
        return done("no certificate: an undamped pole in the band makes |G| unbounded")
    notes = ["A is not Hurwitz"] if np.max(np.linalg.eigvals(real["A"]).real) >= 0 else []
    pre = _modal_form(real["A"], real["B"], real["C"], real["w2"]) if modal else None
    checks = [("original", real, None)]
    if pre is None:
        if modal:
            notes.append("no well-conditioned modal form, solved in the balanced realisation")
        solve_in, Ti = real, np.eye(n)
    else:
        modal_real = {**real, "A": pre["A"], "B": pre["B"], "C": pre["C"]}
        solve_in, Ti = {**modal_real, "A": pre["A_solve"], "B": pre["B_solve"]}, np.linalg.inv(pre["T"])
        lam = np.linalg.eigvals(real["A"])
        omegas = [real["wbar"]] + list(np.geomspace(real["wbar"], 10 * max(np.abs(lam).max(), real["wbar"]), 40))
        for p_ in lam[(lam.imag > 0) & (lam.imag >= real["wbar"])]:
            z = -p_.real / abs(p_)
            omegas += list(abs(p_.imag) * (1.0 + z * np.array([-1.0, 0.0, 1.0])))
        mismatch = _tf_mismatch(modal_real, real, [w for w in omegas if w >= real["wbar"]])
        if mismatch <= 1e-8:
            checks.append(("modal", modal_real, mismatch))
        else:
            notes.append(f"the modal form's |G| differs from the original's by {mismatch:.1e}, not used for the check")
    note = "".join("; " + x for x in notes)
    lmi = _Lmi(solve_in["A"], solve_in["B"], solve_in["C"], real["w2"], solver)
    best = {"g2": math.inf, "cert": None, "how": ""}
    reasons = []

    def attempt(problem, how):
        Pm, Qm, status = lmi.solve(problem)
        if Pm is None:
            reasons.append(f"{how}: {status}")
            return math.inf
        whys = []
        for name, r, mismatch in checks:
            P, Q = (Ti.T @ Pm @ Ti, Ti.T @ Qm @ Ti) if r is real else (Pm, Qm)
            g2, P, Q, why = _certified_level(r, P, Q)
            if math.isfinite(g2):
                break
            whys.append(f"{why} ({name})")
        else:
            reasons.append(f"{how}: {status}, " + ", ".join(whys))
            return math.inf
        if g2 < best["g2"]:
            where = ("the original realisation" if mismatch is None else
                     f"the modal realisation, |G| equal to the original's within {mismatch:.0e}")
            cert = BandCertificate(r["A"], r["B"], r["C"], P, Q, real["w2"], g2, real["fs"], real["cs"], name,
                                   0.0 if mismatch is None else mismatch)
            best.update(g2=g2, cert=cert, how=f"on {where}; {how}, solver {status}")
        return g2

    g2 = attempt(lmi.minimum, "minimum gamma^2")
    if not (math.sqrt(g2) <= target * (1.0 + rtol)):
        # bisection over the ladder gamma = peak (1 + eps): the smallest eps that is proved
        ladder = [e for e in (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 3.0, 10.0)
                  if target * (1.0 + e) < math.sqrt(best["g2"])]
        lo, hi = -1, len(ladder)
        while hi - lo > 1:
            if time.perf_counter() - t0 > time_limit_s:
                reasons.append(f"time limit {time_limit_s:g} s reached")
                break
            mid = (lo + hi) // 2
            lmi.level.value = (target * (1.0 + ladder[mid])) ** 2
            if attempt(lmi.feasible, f"feasibility at peak*(1+{ladder[mid]:g})") <= 1.01 * lmi.level.value:
                hi = mid
            else:
                lo = mid
        if best["cert"] is None:
            top = target * (1.0 + ladder[-1]) * real["cs"] if ladder else math.inf
            return done(f"no certificate{note}: bisection found no feasible gamma below {top:.6g}; "
                                  + "; ".join(reasons[-2:]))
    if best["cert"] is None:
        return done(f"no certificate{note}: " + "; ".join(reasons[-2:]))
    return done(f"verified in float64 {best['how']}{note}", best["cert"])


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
                                     scale=max(peaks[d].transmissibility, 1e-12), peak=peaks[d].transmissibility)
        out.append(Certificate(d, gamma, peaks[d].transmissibility, req.max_transmissibility,
                               bool(gamma <= req.max_transmissibility), status, time.perf_counter() - t0))
    return out
