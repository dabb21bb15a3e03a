r"""Information matrices and the test-pose criterion rho0 (SPEC).

.. math::
    M = \sum_{ij} H_{ij}^T W_{ij} H_{ij}, \qquad
    \rho_0^2 = \sigma^2 \,\frac{1}{n_0}\sum_{q_0} \mathrm{trace}(J_0 M^{-1} J_0^T)

Each candidate pose contributes ``F_i^T F_i`` with ``F_i`` its stacked
measurement rows (3 per reference point); a point the tracker does not see
contributes zero rows, and a pose measured from station s has its columns
for that station's unknowns.
"""

import numpy as np

from model.unknowns import measurement_jacobian, test_pose_jacobian

__all__ = ["measurement_rows", "test_pose_rows", "plan_information", "rho0_from_information", "plan_rho0"]


def measurement_rows(robot, q, unknowns, *, station=None, visible=None, **kwargs):
    """Stacked rows ``F_i`` of each configuration: array, shape (K, 3 n_points, n_x) [mm per unit].

    station : int array (K,), optional
        Index into ``unknowns.station_ids`` of each configuration (default all the first);
        for design every station sits at the base frame (M does not depend on its pose).
    visible : bool array (K, n_points), optional
        The points measured; the rows of the others are zero.
    """
    if station is not None and "station_of_config" not in kwargs:
        station = np.asarray(station, dtype=int)
        n_st = int(station.max()) + 1 if station.size else 1
        kwargs.update(station_of_config=station, station_poses=[(np.eye(3), np.zeros(3))] * n_st)
    H = measurement_jacobian(robot, q, unknowns, **kwargs)
    if visible is not None:
        H *= np.asarray(visible, dtype=float)[:, :, None, None]
    return H.reshape(H.shape[0], -1, unknowns.size)


def test_pose_rows(robot, test_poses, unknowns, **kwargs):
    """``J0`` of every test pose stacked: array, shape (3 n_test_poses, n_x)."""
    J0 = test_pose_jacobian(robot, np.atleast_2d(test_poses), unknowns, **kwargs)
    return J0.reshape(-1, unknowns.size)


def plan_information(F, repeats):
    r""":math:`M = \sum_i r_i F_i^T F_i`; F shape (m, rows, n_x), repeats shape (m,)."""
    F = np.asarray(F, dtype=float)
    r = np.asarray(repeats, dtype=float)
    return np.einsum("i,ira,irb->ab", r, F, F)


def rho0_from_information(M, J0, sigma, n_test_poses=1):
    r""":math:`\sigma\sqrt{\mathrm{trace}(J_0 M^{-1} J_0^T)/n_0}` [mm]; ``inf`` when M is singular."""
    scale = np.sqrt(np.diag(M))
    if np.any(scale <= 0):
        return np.inf
    Ms = M / np.outer(scale, scale)
    try:
        L = np.linalg.cholesky(Ms)
    except np.linalg.LinAlgError:
        return np.inf
    if np.linalg.cond(Ms) > 1e14:
        return np.inf
    X = np.linalg.solve(L, (J0 / scale).T)
    return float(sigma * np.sqrt(np.sum(X * X) / n_test_poses))


def plan_rho0(robot, q, repeats, unknowns, test_poses, sigma, *, station=None, visible=None):
    """rho0 [mm] of a plan: poses ``q`` (m, n_joints) [deg], ``repeats`` (m,), ``sigma`` [mm]
    (``station``, ``visible``: see :func:`measurement_rows`)."""
    F = measurement_rows(robot, q, unknowns, station=station, visible=visible)
    J0 = test_pose_rows(robot, test_poses, unknowns)
    return rho0_from_information(plan_information(F, repeats), J0, sigma, np.atleast_2d(test_poses).shape[0])
