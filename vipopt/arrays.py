"""Modal data of flexible solar arrays in hybrid coordinates (Eqs. 2-4, 8).

Each array is a uniform panel cantilevered at its hinge line, in the array frame f_fj::

      z_f  (width W, hinge line along z_f at y_f = 0)
       |
       |______________________
       |                      |
   o_f +----------------------+----> y_f  (span L, radial, away from the bus)
       |______________________|
                                  x_f: panel normal (tangential to the bus)

Modes are mass-normalised (M_f = E). Out-of-plane bending moves the panel along x_f with the
Euler-Bernoulli cantilever shapes; torsion rotates it about y_f with the St Venant shapes
sin((2n-1) pi y / 2L). The modal momentum and angular momentum (about o_f) are

    P_f = int phi dm,        H_f = int rho^x phi dm.
"""

import math
from functools import lru_cache

import numpy as np
from scipy.optimize import brentq

__all__ = ["cantilever_beta", "cantilever_sigma", "cantilever_mode_shape", "array_modal_matrices", "body_frame_coupling"]


@lru_cache(maxsize=None)
def cantilever_beta(n):
    """n-th root (n >= 1) of cos(b) cosh(b) + 1 = 0, the cantilever eigenvalue beta_n L."""
    guess = (2 * n - 1) * math.pi / 2
    return brentq(lambda b: math.cos(b) * math.cosh(b) + 1.0, guess - 0.6, guess + 0.6, xtol=1e-15)


def cantilever_sigma(n):
    """sigma_n = (sinh b - sin b) / (cosh b + cos b) of the n-th cantilever mode."""
    b = cantilever_beta(n)
    return (math.sinh(b) - math.sin(b)) / (math.cosh(b) + math.cos(b))


def cantilever_mode_shape(n, xi):
    """Cantilever bending shape psi_n(xi), xi = y/L, normalised so that int_0^1 psi^2 = 1.

    psi = cosh(b xi) - cos(b xi) - sigma (sinh(b xi) - sin(b xi)), evaluated in the form
    ((1 - sigma) e^(b xi) + (1 + sigma) e^(-b xi)) / 2 - cos(b xi) + sigma sin(b xi) with
    1 - sigma = (e^-b + cos b + sin b) / (cosh b + cos b), which stays accurate for high modes.
    """
    b = cantilever_beta(n)
    sigma = cantilever_sigma(n)
    one_minus = (math.exp(-b) + math.cos(b) + math.sin(b)) / (math.cosh(b) + math.cos(b))
    x = b * np.asarray(xi, float)
    return 0.5 * one_minus * np.exp(x) + 0.5 * (1.0 + sigma) * np.exp(-x) - np.cos(x) + sigma * np.sin(x)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(400)
_XI = 0.5 * (_GL_X + 1.0)
_W = 0.5 * _GL_W


def _bending_integrals(n):
    psi = cantilever_mode_shape(n, _XI)
    return float(_W @ psi), float(_W @ (_XI * psi))


def _torsion_integral(n):
    # theta_n = sqrt(2) sin((2n-1) pi xi / 2), int theta^2 = 1, int theta = 2 sqrt(2) / ((2n-1) pi)
    return 2.0 * math.sqrt(2.0) / ((2 * n - 1) * math.pi)


def array_modal_matrices(array):
    """Modal momentum P_f and angular momentum H_f of one array, in its own frame.

    Parameters
    ----------
    array : SolarArray

    Returns
    -------
    P_f : ndarray, shape (3, m)
        Modal momentum (kg^0.5).
    H_f : ndarray, shape (3, m)
        Modal angular momentum about the array frame origin (kg^0.5 m).
    """
    m = array.mode_count
    if array.mode_kinds is None:
        return (np.array(array.modal_momentum_sqrt_kg, float).reshape(3, m),
                np.array(array.modal_angular_momentum_sqrt_kg_m, float).reshape(3, m))
    P = np.zeros((3, m))
    H = np.zeros((3, m))
    root_m = math.sqrt(array.mass_kg)
    count = {"bending": 0, "torsion": 0}
    for k, kind in enumerate(array.mode_kinds):
        count[kind] += 1
        n = count[kind]
        if kind == "bending":
            i_psi, i_xi_psi = _bending_integrals(n)
            P[0, k] = root_m * i_psi
            H[2, k] = -root_m * array.span_m * i_xi_psi  # rho x e_x = (0, z, -y)
        else:
            H[1, k] = root_m * array.width_m / math.sqrt(12.0) * _torsion_integral(n)
    return P, H


def body_frame_coupling(array):
    """Translational and rotational coupling of one array in the bus frame about o_b.

    Returns ``(A^T P_f, A^T H_f + r_bf^x A^T P_f)``, each of shape (3, m): the blocks of M_2 in
    Eq. 11 (docs/model.md, "Array coupling").
    """
    from .geometry import skew

    P, H = array_modal_matrices(array)
    At = np.asarray(array.rotation, float).T
    Pb = At @ P
    return Pb, At @ H + skew(array.position_m) @ Pb
