"""Hexapod geometry: joint positions and strut directions (Eq. 9).

::

        p_i (upper joints, from o_u)         o_u ----- upper joint plane
           \\        /                         |
            \\ s_i  /     strut i: q_i -> p_i  |  h = joint_plane_separation_m
             \\    /                           |
        q_i (base joints, from o_d)          o_d ----- base joint plane
                                               |  r_db
                                             o_b   bus body-frame origin
"""

import numpy as np

__all__ = ["strut_vectors", "strut_directions", "strut_lengths_m", "skew"]


def skew(v):
    """Cross-product matrix v^x, so that skew(a) @ b == cross(a, b)."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def strut_vectors(struts):
    """Vectors from base joint q_i to upper joint p_i in the base frame (m), shape (N, 3)."""
    h = np.array([0.0, 0.0, struts.joint_plane_separation_m])
    return struts.upper_joints_m + h - struts.lower_joints_m


def strut_lengths_m(struts):
    """Strut lengths |p_i + h e_z - q_i| (m), shape (N,)."""
    return np.linalg.norm(strut_vectors(struts), axis=1)


def strut_directions(struts):
    """Unit strut vectors s_ui of Eq. 9, pointing from base to upper joint, shape (N, 3)."""
    v = strut_vectors(struts)
    return v / np.linalg.norm(v, axis=1, keepdims=True)
