r"""The measurement tool: reference points and the TCP that moves with them.

SPEC: the TCP is rigidly attached to the reference points; it moves by the
least-squares rigid motion (Kabsch) carrying their nominal positions to their
estimates.
"""

import numpy as np

from .rotations import skew

__all__ = ["rigid_fit", "moved_tcp", "tcp_sensitivity"]


def rigid_fit(source_points, target_points, collinear_tolerance=1e-9):
    r"""Least-squares rigid motion (Kabsch/Horn) with :math:`y \approx t + R x`.

    .. math:: \min_{R, t} \sum_j \| y_j - t - R x_j \|^2

    For collinear points (two, say) the rotation about their line is not
    determined: the smallest rotation carrying one line onto the other is taken.

    Parameters
    ----------
    source_points, target_points : array, shape (n, 3), [mm]
    collinear_tolerance : float
        Points count as collinear when the second singular value of their
        cross-covariance is below this fraction of the first.

    Returns
    -------
    R : array, shape (3, 3)
    t : array, shape (3,), [mm]
    """
    x = np.asarray(source_points, dtype=float)
    y = np.asarray(target_points, dtype=float)
    cx, cy = x.mean(axis=0), y.mean(axis=0)
    if x.shape[0] < 2:
        return np.eye(3), cy - cx
    H = (x - cx).T @ (y - cy)
    U, s, Vt = np.linalg.svd(H)
    if s[0] <= 1e-12 * max(1.0, float(np.sum((x - cx) ** 2))):
        return np.eye(3), cy - cx                      # coincident points: translation only
    if s[1] <= collinear_tolerance * s[0]:
        # Collinear points (or two): the rotation about their line is undetermined; take the
        # smallest rotation carrying the nominal line onto the estimated one (as the
        # pseudo-inverse of tcp_sensitivity does to first order).
        R = _smallest_rotation(U[:, 0], Vt[0])
        return R, cy - R @ cx
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, cy - R @ cx


def _smallest_rotation(a, b):
    r"""Rotation of least angle taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    from .rotations import rotation_from_vector

    axis = np.cross(a, b)
    sin_angle = np.linalg.norm(axis)
    cos_angle = float(np.dot(a, b))
    if sin_angle < 1e-15:
        if cos_angle > 0:
            return np.eye(3)
        perpendicular = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return rotation_from_vector(np.pi * perpendicular / np.linalg.norm(perpendicular))
    return rotation_from_vector(axis / sin_angle * np.arctan2(sin_angle, cos_angle))


def moved_tcp(nominal_points, nominal_tcp, estimated_points):
    """TCP [mm, in F] after the rigid motion from nominal to estimated points."""
    R, t = rigid_fit(nominal_points, estimated_points)
    return t + R @ np.asarray(nominal_tcp, dtype=float)


def tcp_sensitivity(tool_points, tcp):
    r"""Derivative of the moved TCP with respect to each reference point, linearised.

    With :math:`r_j = u_j - c` (c the centroid) and
    :math:`A = \sum_j (|r_j|^2 I - r_j r_j^T)`,

    .. math:: \frac{\partial\, tcp}{\partial u_j} = \frac{I}{n} - [tcp - c]_\times A^{+} [r_j]_\times

    (for the centroid, simply I/n).

    Returns
    -------
    array, shape (3, n_points, 3): ``S[:, j, :]`` is the 3x3 block of point j [mm/mm].
    """
    u = np.asarray(tool_points, dtype=float).reshape(-1, 3)
    n = u.shape[0]
    c = u.mean(axis=0)
    r = u - c
    A = np.sum(np.einsum("ni,ni->n", r, r)) * np.eye(3) - r.T @ r
    A_pinv = np.linalg.pinv(A, rcond=1e-10)
    lever = skew(np.asarray(tcp, dtype=float) - c)
    S = np.empty((3, n, 3))
    for j in range(n):
        S[:, j, :] = np.eye(3) / n - lever @ A_pinv @ skew(r[j])
    return S
