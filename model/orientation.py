r"""Orientation conventions of robot controllers, and frames given as X,Y,Z,RX,RY,RZ.

Each convention maps between CSV columns and a rotation matrix R (the tool
frame's axes in the frame the target is written in):

============  ==================  ===============================================
convention    columns             R
============  ==================  ===============================================
``abc``       ``a,b,c`` [deg]     :math:`R_z(a)\,R_y(b)\,R_x(c)` (KUKA)
``wpr``       ``w,p,r`` [deg]     :math:`R_z(r)\,R_y(p)\,R_x(w)` (FANUC)
``quat``      ``qw,qx,qy,qz``     unit quaternion, scalar first (ABB)
``rotvec``    ``rx,ry,rz`` [deg]  :math:`\exp([r]_\times)` (rotation vector)
============  ==================  ===============================================

Angles written out: Euler angles with b (p) in [-90, 90] deg, the others in
(-180, 180] deg (at b = +-90 deg the first angle carries the whole turn about
z, the last is 0); quaternions with qw >= 0; rotation vectors of norm <= 180 deg.
"""

import numpy as np

from .kinematics import DEG
from .rotations import rotation_from_vector, vector_from_rotation

__all__ = ["CONVENTIONS", "ORIENTATION_COLUMNS", "rotation_from_orientation", "orientation_from_rotation",
           "orientation_problems", "convention_from_header", "frame_from_xyz_rotvec"]

#: Columns of each convention, in file order.
ORIENTATION_COLUMNS = {
    "abc": ("a", "b", "c"),
    "wpr": ("w", "p", "r"),
    "quat": ("qw", "qx", "qy", "qz"),
    "rotvec": ("rx", "ry", "rz"),
}
CONVENTIONS = tuple(ORIENTATION_COLUMNS)

#: A quaternion is normalised when its norm is within this of 1, refused beyond.
QUATERNION_NORM_TOLERANCE = 1e-3
#: A quaternion shorter than this has no direction.
QUATERNION_ZERO_NORM = 1e-9


def _elementary(axis, angle):
    """R_axis(angle) for angle [rad] of shape (K,): array (K, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def _zyx(z, y, x):
    """R_z(z) R_y(y) R_x(x), angles [deg] (K,)."""
    return _elementary("z", z * DEG) @ _elementary("y", y * DEG) @ _elementary("x", x * DEG)


def _zyx_angles(R):
    """(z, y, x) [deg] with R = R_z(z) R_y(y) R_x(x); y in [-90, 90], x = 0 at y = +-90.

    z from the first column (from the second one at y = +-90), then y and x from
    :math:`R_z(z)^T R = R_y(y) R_x(x)`, so that the three are consistent near y = +-90 too.
    """
    cos_y = np.hypot(R[:, 0, 0], R[:, 1, 0])
    locked = cos_y < 1e-12
    z = np.where(locked, np.arctan2(-R[:, 0, 1], R[:, 1, 1]), np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    cz, sz = np.cos(z), np.sin(z)
    y = np.arctan2(-R[:, 2, 0], cz * R[:, 0, 0] + sz * R[:, 1, 0])
    x = np.arctan2(sz * R[:, 0, 2] - cz * R[:, 1, 2], cz * R[:, 1, 1] - sz * R[:, 0, 1])
    return z / DEG, y / DEG, x / DEG


def _quaternion_matrix(q):
    """Rotation of unit quaternions (qw, qx, qy, qz): array (K, 3, 3)."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def _matrix_quaternion(R):
    """Unit quaternions (qw >= 0) of rotations R (K, 3, 3), from the largest of the four
    diagonal combinations (Shepperd), so that no division is by a small number."""
    K = R.shape[0]
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    case = np.argmax(d, axis=1)
    q = np.empty((K, 4))
    for c in range(4):
        m = case == c
        if not np.any(m):
            continue
        r = R[m]
        if c == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])
            q[m] = np.stack([s / 4, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        else:
            i = c - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, i, i] - r[:, j, j] - r[:, k, k], 0.0))
            v = np.empty((r.shape[0], 4))
            v[:, 0] = (r[:, k, j] - r[:, j, k]) / s
            v[:, 1 + i] = s / 4
            v[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            v[:, 1 + k] = (r[:, k, i] + r[:, i, k]) / s
            q[m] = v
    q[q[:, 0] < 0] *= -1.0
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotation_from_orientation(values, convention):
    r"""Rotation matrices of orientations written in ``convention`` (module table).

    Parameters
    ----------
    values : array, shape (K, n_columns)
        Angles [deg] (``abc``, ``wpr``, ``rotvec``) or quaternions (``quat``, normalised here;
        check them first with :func:`orientation_problems`).
    convention : str
        ``abc``, ``wpr``, ``quat`` or ``rotvec``.

    Returns
    -------
    array, shape (K, 3, 3)
    """
    v = np.atleast_2d(np.asarray(values, dtype=float))
    if convention == "abc":
        return _zyx(v[:, 0], v[:, 1], v[:, 2])
    if convention == "wpr":
        return _zyx(v[:, 2], v[:, 1], v[:, 0])
    if convention == "quat":
        return _quaternion_matrix(v / np.linalg.norm(v, axis=1, keepdims=True))
    if convention == "rotvec":
        return rotation_from_vector(v * DEG)
    raise ValueError(f"unknown orientation convention {convention!r} ({', '.join(CONVENTIONS)})")


def orientation_from_rotation(R, convention):
    """Columns of ``convention`` for rotations R (K, 3, 3): array (K, n_columns), [deg] or unitless.

    Inverse of :func:`rotation_from_orientation` (angle ranges in the module docstring).
    """
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    if convention == "abc":
        a, b, c = _zyx_angles(R)
        return np.stack([a, b, c], axis=1)
    if convention == "wpr":
        r, p, w = _zyx_angles(R)
        return np.stack([w, p, r], axis=1)
    if convention == "quat":
        return _matrix_quaternion(R)
    if convention == "rotvec":
        return vector_from_rotation(R) / DEG
    raise ValueError(f"unknown orientation convention {convention!r} ({', '.join(CONVENTIONS)})")


def orientation_problems(values, convention):
    """Why each orientation of a program cannot be used as given: list of str (``""`` when it can).

    A quaternion of (near) zero norm, or whose norm is not 1 within
    :data:`QUATERNION_NORM_TOLERANCE`. Angles that look like radians: with at
    least two rows, every angle of every row within +-2 pi and one of them beyond
    +-1 (the rows as a whole: a single row near the frame's axes, such as a
    robot's home pose, is legitimately that small in degrees; a whole program in
    radians is caught, one row pasted in radians among degree rows is not).
    """
    v = np.atleast_2d(np.asarray(values, dtype=float))
    out = [""] * v.shape[0]
    if convention == "quat":
        norm = np.linalg.norm(v, axis=1)
        for k in np.flatnonzero(norm < QUATERNION_ZERO_NORM):
            out[k] = "quaternion of zero norm"
        for k in np.flatnonzero((norm >= QUATERNION_ZERO_NORM) & (np.abs(norm - 1) > QUATERNION_NORM_TOLERANCE)):
            out[k] = f"quaternion norm {norm[k]:.6g} is not 1; normalise it"
        return out
    size = np.abs(v)
    if v.shape[0] >= 2 and size.max() <= 2 * np.pi + 1e-9 and size.max() > 1.0:
        columns = ",".join(ORIENTATION_COLUMNS[convention])
        out = [f"angles {columns}: every row lies within +-2 pi ({size.max():.3g}); they look like radians, "
               "give degrees"] * v.shape[0]
    return out


def convention_from_header(header, requested=None):
    """The orientation convention of a Cartesian header, or a ValueError saying why not.

    ``requested`` (``--orientation``) must have its columns in the header; without it,
    exactly one convention's columns must be there, complete.
    """
    present = {c: [n for n in cols if n in header] for c, cols in ORIENTATION_COLUMNS.items()}
    accepted = "; ".join(f"{c}: {','.join(cols)}" for c, cols in ORIENTATION_COLUMNS.items())
    if requested is not None:
        missing = [n for n in ORIENTATION_COLUMNS[requested] if n not in header]
        if missing:
            found = [c for c, cols in present.items() if len(cols) == len(ORIENTATION_COLUMNS[c])]
            also = f"; the header has the {found[0]} columns" if found else ""
            raise ValueError(f"--orientation {requested}: header lacks column(s) {','.join(missing)}{also}")
        return requested
    complete = [c for c, cols in present.items() if len(cols) == len(ORIENTATION_COLUMNS[c])]
    if len(complete) == 1:
        return complete[0]
    if len(complete) > 1:
        raise ValueError(f"header has the columns of several orientation conventions ({', '.join(complete)}); "
                         "choose one with --orientation")
    partial = [f"{','.join(cols)} ({c})" for c, cols in present.items() if cols]
    got = f"; found only {'; '.join(partial)}" if partial else ""
    raise ValueError(f"x,y,z without orientation columns{got}: expected one of {accepted}")


def frame_from_xyz_rotvec(values):
    r"""A frame given as ``X,Y,Z,RX,RY,RZ``: translation [mm] and rotation vector [deg].

    .. math:: p_{outer} = t + R\,p_{inner}, \qquad R = \exp([r]_\times)

    Returns
    -------
    R : array, shape (3, 3)
    t : array, shape (3,), [mm]
    """
    v = np.asarray(values, dtype=float).reshape(6)
    return rotation_from_vector(v[3:] * DEG), v[:3].copy()
