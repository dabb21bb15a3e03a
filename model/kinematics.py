r"""Forward kinematics of a chain, vectorized over configurations.

The flange pose is accumulated element by element,
:math:`R \leftarrow R\,\mathrm{Rot}_a(\theta)`, :math:`p \leftarrow p + d\,R e_a`,
with no 4x4 products. Optionally the frame *before* chosen elements is
recorded (its axis in the base frame and its origin), which is all the
Jacobians need.

Inside, frames are stored component-major: ``F[a, c, k]`` is component c of
axis a of the frame in configuration k, so every update runs on contiguous
vectors of length K; an element whose value is the same in every
configuration (a fixed transform or a parameter) costs scalar trigonometry,
and a zero one costs nothing.
"""

import numpy as np

__all__ = ["ChainEvaluation", "evaluate_chain", "chain_frames"]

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


def chain_frames(kinds, axes, element_values, n_configs, record=()):
    """Accumulate a chain, component-major (the core of :func:`evaluate_chain`).

    Parameters
    ----------
    kinds : sequence of str, length n_elements
        ``"T"`` or ``"R"`` per element.
    axes : sequence of int, length n_elements
        0, 1, 2 for x, y, z.
    element_values : sequence, length n_elements
        Per element a float (same in every configuration) or an array of shape
        (K,): [mm] for translations, [deg] for rotations.
    n_configs : int
        K.
    record : sequence of int
        Element indices whose frame (before the element) is recorded.

    Returns
    -------
    F : array, shape (3, 3, K)
        ``F[a, c, k]``: component c of the flange's axis a [-], i.e. ``R[k, c, a]``.
    p : array, shape (3, K), [mm]
        Flange origin.
    rec_axes, rec_origins : arrays, shape (3, K, n_recorded)
        Axis [-] and origin [mm] of each recorded element's frame, component first.
    """
    K = int(n_configs)
    F = np.zeros((3, 3, K))
    for a in range(3):
        F[a, a] = 1.0
    p = np.zeros((3, K))
    slot = {e: i for i, e in enumerate(record)}
    rec_axes = np.empty((3, K, len(slot)))
    rec_origins = np.empty((3, K, len(slot)))
    for e, (kind, a) in enumerate(zip(kinds, axes)):
        if e in slot:
            rec_axes[:, :, slot[e]] = F[a]
            rec_origins[:, :, slot[e]] = p
        v = element_values[e]
        constant = np.ndim(v) == 0
        if constant and v == 0.0:
            continue
        if kind == "T":
            p += F[a] * v
            continue
        i, j = (a + 1) % 3, (a + 2) % 3
        c, s = np.cos(v * DEG), np.sin(v * DEG)   # scalars for a constant element
        fi, fj = F[i], F[j]
        new_i = fi * c
        new_i += fj * s
        fj *= c
        fj -= fi * s
        F[i] = new_i
    return F, p, rec_axes, rec_origins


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
    columns = []
    for e in range(values.shape[1]):
        v = values[:, e]
        columns.append(float(v[0]) if K and np.all(v == v[0]) else np.ascontiguousarray(v))
    F, p, rec_axes, rec_origins = chain_frames(kinds, axes, columns, K, record)
    return ChainEvaluation(F.transpose(2, 1, 0).copy(), p.T.copy(),
                           rec_axes.transpose(1, 2, 0).copy(), rec_origins.transpose(1, 2, 0).copy())
