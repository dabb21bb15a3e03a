r"""Held-out measurements against an identification: how well the calibration generalises.

.. math:: e_r = y_r - \hat t_s - \hat R_s\,\big(p_F(q_c, \hat\pi) + R_F(q_c, \hat\pi)\,\hat u_j\big)

with the identified robot, stations and tool points, nothing refitted.
"""

import numpy as np

from model.errors import DataFileError

from .measurements import check_measurements
from .residuals import analyse_residuals

__all__ = ["validation_residuals"]


def validation_residuals(result, measurements):
    """Residuals [mm] of held-out ``measurements`` with ``result``'s model, stations and tool points.

    Every station of ``measurements`` must be a station of the identification (with the base
    known, every station is the robot base frame).

    Returns
    -------
    ResidualAnalysis
    """
    robot = result.robot
    check_measurements(measurements, robot)
    m = measurements
    poses = dict(result.station_poses)
    if "base" in result.known:
        poses.update({sid: (np.eye(3), np.zeros(3)) for sid in m.station_ids})
    unknown = [sid for sid in m.station_ids if sid not in poses]
    if unknown:
        raise DataFileError(m.source, f"station(s) {', '.join(unknown)} were not identified (identified: "
                                      f"{', '.join(result.station_poses)}); held-out data must come from "
                                      "the stations of the identification")
    p = robot.positions(m.q, result.deviation_vector(), points=result.tool_points)[m.config, m.point - 1]
    R = np.stack([poses[sid][0] for sid in m.station_ids])[m.station]
    t = np.stack([poses[sid][1] for sid in m.station_ids])[m.station]
    e = m.xyz - t - np.einsum("rab,rb->ra", R, p)
    return analyse_residuals(e, m)
