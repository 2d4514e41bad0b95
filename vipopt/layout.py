"""Named slices of the coordinate vector and of the wrenches.

Coordinates (Eq. 11, seed paper)::

    x = [ t | theta_p | b | theta_b | q_f1 | q_f2 | ... ]
          0:3   3:6    6:9   9:12    12 + ...
        '--- payload ---'--- bus ---'--- array modes ---'

t is the displacement of the upper joint-plane centre o_u (m), theta_p the payload's small
rotation (rad), b the displacement of the bus body-frame origin o_b (m), theta_b the bus's small
rotation (rad) and q_fj the mass-normalised modal coordinates of array j, m_j of them.

Inputs and outputs of the model are wrenches ``[force (N); torque (N m)]``: the CMG wrench on the
payload about o_u (columns of U) and the wrench reaching the bus about o_b (rows of K_e and C_e,
Eq. 12). The six rigid-body modes (columns of ``rigid_modes``) are ordered likewise: three
translations, then three rotations about o_b.
"""

__all__ = ["PAYLOAD_TRANSLATION", "PAYLOAD_ROTATION", "BUS_TRANSLATION", "BUS_ROTATION", "PAYLOAD", "BUS",
           "RIGID_DOFS", "MODES", "dof_count", "array_modes", "FORCE", "TORQUE", "WRENCH_NAMES",
           "RIGID_TRANSLATION", "RIGID_ROTATION"]

#: t, the displacement of o_u (m).
PAYLOAD_TRANSLATION = slice(0, 3)
#: theta_p, the payload's small rotation (rad).
PAYLOAD_ROTATION = slice(3, 6)
#: b, the displacement of o_b (m).
BUS_TRANSLATION = slice(6, 9)
#: theta_b, the bus's small rotation (rad).
BUS_ROTATION = slice(9, 12)
#: [t, theta_p].
PAYLOAD = slice(0, 6)
#: [b, theta_b].
BUS = slice(6, 12)
#: Number of rigid-body coordinates (payload and bus) ahead of the array modes.
RIGID_DOFS = 12
#: Every array modal coordinate, q_f1 onwards.
MODES = slice(RIGID_DOFS, None)

#: Force part of a wrench 6-vector (N).
FORCE = slice(0, 3)
#: Torque part of a wrench 6-vector (N m).
TORQUE = slice(3, 6)
#: Names of a wrench's six components, in order.
WRENCH_NAMES = ("force_x_n", "force_y_n", "force_z_n", "torque_x_n_m", "torque_y_n_m", "torque_z_n_m")

#: Columns of ``rigid_modes`` that translate the whole structure.
RIGID_TRANSLATION = slice(0, 3)
#: Columns of ``rigid_modes`` that rotate the whole structure about o_b.
RIGID_ROTATION = slice(3, 6)


def dof_count(counts):
    """Length of the coordinate vector, 12 + sum m_j.

    Parameters
    ----------
    counts : sequence of int
        Number of modes m_j of each array.

    Returns
    -------
    int
    """
    return RIGID_DOFS + sum(counts)


def array_modes(j, counts):
    """Slice of the modal coordinates q_fj of array j.

    Parameters
    ----------
    j : int
        Array index (0-based).
    counts : sequence of int
        Number of modes m_j of each array.

    Returns
    -------
    slice
    """
    if not 0 <= j < len(counts):
        raise IndexError(f"array index j: expected 0 <= j < {len(counts)}, found {j!r}")
    start = RIGID_DOFS + sum(counts[:j])
    return slice(start, start + counts[j])
