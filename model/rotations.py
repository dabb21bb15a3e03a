"""Rotation matrices, rotation vectors and skew matrices, vectorized.

Angles are in radians inside these helpers; callers convert from degrees.
"""

import numpy as np

__all__ = ["skew", "rotation_from_vector", "vector_from_rotation", "rotation_from_rpy", "rpy_from_rotation"]


def rotation_from_rpy(rpy):
    r"""Fixed-axis roll, pitch, yaw (URDF's ``rpy``): :math:`R = R_z(y)\,R_y(p)\,R_x(r)`.

    rpy : array, shape (3,), [rad]  ->  R : array, shape (3, 3)
    """
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rpy_from_rotation(R, gimbal_tolerance=1e-12):
    r"""Roll, pitch, yaw of ``R`` with :math:`R = R_z(y)\,R_y(p)\,R_x(r)` (inverse of
    :func:`rotation_from_rpy`), pitch in [-pi/2, pi/2].

    At pitch = ±pi/2 (``cos p`` below ``gimbal_tolerance``) only y -/+ r is
    determined; r = 0 is taken.

    R : array, shape (3, 3)  ->  array, shape (3,), [rad]
    """
    R = np.asarray(R, dtype=float)
    cp = np.hypot(R[0, 0], R[1, 0])
    p = np.arctan2(-R[2, 0], cp)
    if cp < gimbal_tolerance:
        return np.array([0.0, p, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), p, np.arctan2(R[1, 0], R[0, 0])])


def skew(v):
    r"""Skew matrix of ``v``: :math:`[v]_\times w = v \times w`.

    v : array, shape (..., 3)  ->  array, shape (..., 3, 3)
    """
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rotation_from_vector(rotvec):
    r"""Rodrigues' formula :math:`R = I + \sin\theta [k]_\times + (1-\cos\theta)[k]_\times^2`.

    rotvec : array, shape (..., 3), [rad]  ->  R : array, shape (..., 3, 3)
    """
    rotvec = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    K = skew(rotvec)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def vector_from_rotation(R):
    r"""Rotation vector of ``R`` (inverse of :func:`rotation_from_vector`), vectorized.

    .. math:: \theta = \operatorname{atan2}(\|a\|, (\operatorname{tr} R - 1)/2),\quad
              a = \tfrac12 (R_{21}-R_{12},\ R_{02}-R_{20},\ R_{10}-R_{01}),\quad
              r = \theta\, a / \|a\|

    with the axis taken from the symmetric part of R near :math:`\theta = \pi`.

    R : array, shape (..., 3, 3)  ->  array, shape (..., 3), [rad], norm in [0, pi]
    """
    R = np.asarray(R, dtype=float)
    cos_theta = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    axis_sin = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                         R[..., 1, 0] - R[..., 0, 1]], axis=-1) / 2.0
    sin_theta = np.linalg.norm(axis_sin, axis=-1)
    theta = np.arctan2(sin_theta, cos_theta)   # better conditioned than arccos
    # theta < 1e-6: sin(theta) k ~ theta k; otherwise scale by theta / sin(theta).
    scale = np.where(theta < 1e-6, 1.0, theta / np.where(sin_theta > 0, sin_theta, 1.0))
    out = axis_sin * scale[..., None]
    near_pi = np.pi - theta <= 1e-4
    if np.any(near_pi):
        # Near pi: axis from the symmetric part, k k^T = (R + R^T - 2 cos(theta) I) / (2 (1 - cos(theta))),
        # sign from the antisymmetric part.
        Rn, cn, an, tn = R[near_pi], cos_theta[near_pi], axis_sin[near_pi], theta[near_pi]
        B = (Rn + np.swapaxes(Rn, -1, -2) - 2.0 * cn[:, None, None] * np.eye(3)) / (2.0 * (1.0 - cn))[:, None, None]
        i = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        rows = np.arange(len(i))
        k = B[rows, i] / np.sqrt(np.maximum(B[rows, i, i], 1e-300))[:, None]
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
        k[np.einsum("ki,ki->k", k, an) < 0] *= -1.0
        out[near_pi] = k * tn[:, None]
    return out
