r"""Starting point of the identification, from the data alone.

Per station, the closed-form rigid fit (Kabsch/Horn) of the measured points to
their nominal positions in the robot base frame,

.. math:: \min_{R_s, t_s} \sum_{r \in s} \| y_r - t_s - R_s\, p^{nom}_r \|^2,

which holds for any rotation and any distance; then the tool points from the
nominal model by linear least squares (the linear systems of eqs. 17-20,
written exactly: :math:`y_r - t_s - R_s p_F = R_s R_F\, u_j`),

.. math:: u_j = \Big(\sum_{r \ni j} A_r^T W_r A_r\Big)^{-1} \sum_{r \ni j} A_r^T W_r (y_r - t_s - R_s p_F),
          \qquad A_r = R_s R_F,

and the station fit once more with these points.
"""

import numpy as np

from model.errors import IdentifiabilityError
from model.tool import rigid_fit

from .problem import Estimate

__all__ = ["initial_estimate", "fit_stations", "fit_tool_points"]


def fit_stations(robot, measurements, tool_points, *, deviations=None, rtol=1e-6):
    """Kabsch fit of every station: lists of R (3, 3) and t (3,) [mm], ``y = t + R p``.

    Raises
    ------
    IdentifiabilityError
        A station whose points are fewer than three or collinear.
    """
    m = measurements
    p = robot.positions(m.q, deviations, points=tool_points)[m.config, m.point - 1]
    rotations, translations = [], []
    for s, sid in enumerate(m.station_ids):
        rows = m.station == s
        ps, ys = p[rows], m.xyz[rows]
        centred = ps - ps.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False) if ps.shape[0] >= 2 else np.zeros(1)
        if ps.shape[0] < 3 or sv.size < 2 or sv[0] == 0 or sv[1] <= rtol * sv[0]:
            names = [f"{sid}.{x}" for x in ("tx", "ty", "tz", "rx", "ry", "rz")]
            raise IdentifiabilityError(
                f"{m.source}: station {sid} has {int(rows.sum())} measured point(s) that are fewer than three "
                f"or lie on one line: its pose ({', '.join(names)}) cannot be identified; measure more "
                "points or configurations from it", names)
        R, t = rigid_fit(ps, ys)
        rotations.append(R)
        translations.append(t)
    return rotations, translations


def fit_tool_points(robot, measurements, rotations, translations, tool_points, *, deviations=None,
                    whitening=None):
    """Tool points [mm in F] by weighted linear least squares given the stations.

    Points never measured keep their value from ``tool_points``.

    Returns
    -------
    array, shape (n_points, 3), [mm]
    """
    m = measurements
    R_F, o_F = robot.flange_pose(m.q, deviations)
    Rs = np.stack(rotations)[m.station]
    ts = np.stack(translations)[m.station]
    A = Rs @ R_F[m.config]                                          # (n_rows, 3, 3)
    b = m.xyz - ts - np.einsum("rab,rb->ra", Rs, o_F[m.config])     # (n_rows, 3)
    if whitening is not None:
        A = whitening @ A
        b = np.einsum("rab,rb->ra", whitening, b)
    u = np.array(tool_points, dtype=float, copy=True)
    for j in range(robot.n_points):
        rows = m.point == j + 1
        if not rows.any():
            continue
        N = np.einsum("rab,rac->bc", A[rows], A[rows])
        g = np.einsum("rab,ra->b", A[rows], b[rows])
        u[j] = np.linalg.solve(N, g)
    return u


def initial_estimate(robot, measurements, unknowns, *, whitening=None, refinements=2):
    """Nominal robot, Kabsch stations and least-squares tool points.

    With the base known the stations are the robot base frame (identity); with
    the tool known the tool points are nominal.

    Returns
    -------
    Estimate
    """
    m = measurements
    n_st = len(m.station_ids)
    dev = np.zeros(len(robot.parameter_names))
    u = robot.tool_points.copy()
    base_known = not unknowns.station_ids
    tool_known = not unknowns.point_indices
    if base_known:
        rotations = [np.eye(3)] * n_st
        translations = [np.zeros(3)] * n_st
    else:
        rotations, translations = fit_stations(robot, m, u)
    for k in range(refinements if not tool_known else 0):
        u = fit_tool_points(robot, m, rotations, translations, u, whitening=whitening)
        if not base_known:
            rotations, translations = fit_stations(robot, m, u)
    return Estimate(dev, np.stack(rotations), np.stack(translations), u)
