"""Frequency responses of the transmissibility matrix G(s) (Eqs. 13-14).

G(jw) maps the CMG wrench on the payload u = [F_d; T_d] to the wrench reaching the bus
F_e = [force; torque about o_b]. Three ways of computing it are offered; they agree to rounding
error and the tests check that:

``"flexible"`` (default)
    Rigid-body modes removed exactly (they do not deform the struts, so they never reach F_e);
    a batched solve of (-w^2 M_f + jw C_f + K_f) on the flexible subspace. Exact at w = 0.
``"direct"``
    Batched solve of (-w^2 M + jw C + K) x = U u, then F_e = (K_e + jw C_e) x. Singular at w = 0.
``"statespace"``
    Eq. 14 literally, C_z (jw I - A)^-1 B, by a batched linear solve (never by diagonalising the
    defective A).
"""

import numpy as np

__all__ = ["frequency_response", "FlexibleSystem"]


class FlexibleSystem:
    """Pre-factored flexible-subspace matrices of a model, for repeated evaluation.

    Parameters
    ----------
    model : StructuralModel
    """

    def __init__(self, model):
        Q = model.flexible_basis
        self.Mf = Q.T @ model.M @ Q
        self.Cf = Q.T @ model.C @ Q
        self.Kf = Q.T @ model.K @ Q
        self.Uf = Q.T @ model.U
        self.Kef = model.K_e @ Q
        self.Cef = model.C_e @ Q
        self.relaxation = model.flexible_relaxation  # three-parameter struts' series branches

    def response(self, omega_rad_s, inputs=slice(None), outputs=slice(None)):
        """G(jw) for the given angular frequencies (rad/s), shape (len(w), n_out, n_in)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, float))
        try:
            return self._response(w, inputs, outputs)
        except np.linalg.LinAlgError:
            # a point exactly on an undamped mode: evaluate 1e-9 (relative) beside it, where the
            # response is as large as that mode makes it (or finite, if the channel cannot see it)
            out = []
            for wi in w:
                try:
                    out.append(self._response(np.array([wi]), inputs, outputs))
                except np.linalg.LinAlgError:
                    out.append(self._response(np.array([wi * (1 + 1e-9)]), inputs, outputs))
            return np.concatenate(out)

    def _response(self, w, inputs, outputs):
        jw = 1j * w[:, None, None]
        eta = self._modal(w, inputs)
        out = self.Kef[outputs] + jw * self.Cef[outputs]
        if self.relaxation is not None:
            out = out + self.relaxation.dynamic_output(w)[:, outputs]
        return out @ eta

    #: Frequencies assembled and solved together: a block of dynamic stiffness matrices small
    #: enough to stay in cache (a whole margin grid at once is memory traffic, not arithmetic).
    FREQUENCY_BLOCK = 16

    def _modal(self, w, inputs):
        """(-w^2 M_f + jw C_f + K_f)^-1 U_f for each w, block by block, the real and imaginary
        parts written in place (the same floating-point operations as the whole-grid form)."""
        U = self.Uf[:, inputs]
        n = self.Kf.shape[0]
        out = np.empty((len(w), n, U.shape[1]), complex)
        for start in range(0, len(w), self.FREQUENCY_BLOCK):
            wb = w[start:start + self.FREQUENCY_BLOCK]
            Z = np.empty((len(wb), n, n), complex)
            np.multiply(-(wb[:, None, None] ** 2), self.Mf, out=Z.real)
            Z.real += self.Kf
            np.multiply(wb[:, None, None], self.Cf, out=Z.imag)
            if self.relaxation is not None:
                Z += self.relaxation.dynamic_stiffness(wb)
            out[start:start + len(wb)] = np.linalg.solve(Z, np.broadcast_to(U, (len(wb),) + U.shape))
        return out

    def modal_response(self, omega_rad_s, inputs=slice(None)):
        """Flexible modal coordinates eta(jw) for the given inputs, shape (len(w), n - 6, n_in)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, float))
        try:
            return self._modal(w, inputs)
        except np.linalg.LinAlgError:
            return np.concatenate([self._modal_nudged(np.array([wi]), inputs) for wi in w])

    def _modal_nudged(self, w, inputs):
        try:
            return self._modal(w, inputs)
        except np.linalg.LinAlgError:
            return self._modal(w * (1 + 1e-9), inputs)


def frequency_response(model, freq_hz, method="flexible"):
    """Transmissibility matrix G(j 2 pi f) of Eq. 14.

    Parameters
    ----------
    model : StructuralModel
    freq_hz : array_like
        Frequencies (Hz).
    method : {"flexible", "direct", "statespace"}
        See the module docstring.

    Returns
    -------
    ndarray, shape (len(freq_hz), 6, 6), complex
        Rows are outputs, columns inputs, both ordered x, y, z, rx, ry, rz.
    """
    w = 2 * np.pi * np.atleast_1d(np.asarray(freq_hz, float))
    if method == "flexible":
        return FlexibleSystem(model).response(w)
    if method == "direct":
        jw = 1j * w[:, None, None]
        Z = -(w[:, None, None] ** 2) * model.M + jw * model.C + model.K
        out = model.K_e + jw * model.C_e
        if model.relaxation is not None:
            Z = Z + model.relaxation.dynamic_stiffness(w)
            out = out + model.relaxation.dynamic_output(w)
        x = np.linalg.solve(Z, np.broadcast_to(model.U, (len(w),) + model.U.shape))
        return out @ x
    if method == "statespace":
        A, B, Cz, D = model.state_space()
        n = A.shape[0]
        Z = 1j * w[:, None, None] * np.eye(n) - A
        X = np.linalg.solve(Z, np.broadcast_to(B, (len(w),) + B.shape))
        return Cz @ X + D
    raise ValueError(f"method: expected one of 'flexible', 'direct', 'statespace', found {method!r}")
