"""Rotation matrices, rotation vectors and skew matrices, vectorized.

Angles are in radians inside these helpers; callers convert from degrees.
"""

import numpy as np

__all__ = ["skew", "rotation_from_vector", "vector_from_rotation"]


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
    """Rotation vector of ``R`` (inverse of :func:`rotation_from_vector`).

    R : array, shape (3, 3)  ->  array, shape (3,), [rad], norm in [0, pi]
    """
    R = np.asarray(R, dtype=float)
    cos_theta = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    axis_sin = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    theta = np.arctan2(np.linalg.norm(axis_sin), cos_theta)   # better conditioned than arccos
    if theta < 1e-6:
        return axis_sin  # sin(theta) k ~ theta k
    if np.pi - theta > 1e-4:
        return axis_sin * (theta / np.sin(theta))
    # Near pi: axis from the symmetric part, k k^T = (R + R^T - 2 cos(theta) I) / (2 (1 - cos(theta))),
    # sign from the antisymmetric part.
    B = (R + R.T - 2.0 * cos_theta * np.eye(3)) / (2.0 * (1.0 - cos_theta))
    i = int(np.argmax(np.diag(B)))
    k = B[i] / np.sqrt(max(B[i, i], 1e-300))
    k /= np.linalg.norm(k)
    if np.dot(k, axis_sin) < 0:
        k = -k
    return k * theta
