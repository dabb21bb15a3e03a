r"""Forward kinematics of a chain, vectorized over configurations.

The flange pose is accumulated element by element,
:math:`R \leftarrow R\,\mathrm{Rot}_a(\theta)`, :math:`p \leftarrow p + d\,R e_a`,
with no 4x4 products. Optionally the frame *before* chosen elements is
recorded (its axis in the base frame and its origin), which is all the
Jacobians need.
"""

import numpy as np

__all__ = ["ChainEvaluation", "evaluate_chain"]

DEG = np.pi / 180.0


class ChainEvaluation:
    """Flange pose and recorded element frames for K configurations.

    Attributes
    ----------
    flange_rotation : array, shape (K, 3, 3)
        Rotation of F in the robot base frame (``flange_to_base``).
    flange_origin : array, shape (K, 3), [mm]
    axes : array, shape (K, n_recorded, 3)
        Unit axis of each recorded element, in the base frame.
    origins : array, shape (K, n_recorded, 3), [mm]
        Origin of the frame in which each recorded element acts.
    """

    __slots__ = ("flange_rotation", "flange_origin", "axes", "origins")

    def __init__(self, flange_rotation, flange_origin, axes, origins):
        self.flange_rotation = flange_rotation
        self.flange_origin = flange_origin
        self.axes = axes
        self.origins = origins


def evaluate_chain(kinds, axes, values_deg_or_mm, record=()):
    """Accumulate a chain of elementary transforms.

    Parameters
    ----------
    kinds : sequence of str, length n_elements
        ``"T"`` or ``"R"`` per element.
    axes : sequence of int, length n_elements
        0, 1, 2 for x, y, z.
    values_deg_or_mm : array, shape (K, n_elements)
        Element values: [mm] for translations, [deg] for rotations.
    record : sequence of int
        Element indices whose frame (before the element) is recorded.

    Returns
    -------
    ChainEvaluation
    """
    values = np.asarray(values_deg_or_mm, dtype=float)
    K = values.shape[0]
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    p = np.zeros((K, 3))
    record = list(record)
    slot = {e: i for i, e in enumerate(record)}
    rec_axes = np.empty((K, len(record), 3))
    rec_origins = np.empty((K, len(record), 3))
    for e, (kind, a) in enumerate(zip(kinds, axes)):
        if e in slot:
            rec_axes[:, slot[e]] = R[:, :, a]
            rec_origins[:, slot[e]] = p
        v = values[:, e]
        if kind == "T":
            p += v[:, None] * R[:, :, a]
        else:
            i, j = (a + 1) % 3, (a + 2) % 3
            c = np.cos(v * DEG)[:, None]
            s = np.sin(v * DEG)[:, None]
            col_i = R[:, :, i].copy()
            col_j = R[:, :, j]
            R[:, :, i] = c * col_i + s * col_j
            R[:, :, j] = c * col_j - s * col_i
    return ChainEvaluation(R, p, rec_axes, rec_origins)
