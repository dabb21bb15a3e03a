r"""Held-out measurements against an identification: how well the calibration generalises.

.. math:: e_r = y_r - \hat t_s - \hat R_s\,\big(p_F(q_c, \hat\pi) + R_F(q_c, \hat\pi)\,\hat u_j\big)

with the identified robot, stations and tool points, nothing refitted.
"""

import numpy as np

from model.errors import DataFileError

from .measurements import check_measurements
from .residuals import analyse_residuals

__all__ = ["validation_residuals", "validation_warning"]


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


def validation_warning(result, validation, ratio=10.0):
    """A warning when held-out residuals are far above the fit's (the tracker moved, another robot...).

    Returns the message, or None when the validation RMS is within ``ratio`` times the
    identification's own distance RMS.
    """
    after = result.residuals["after"].overall.distance_rms
    held = validation.overall.distance_rms
    if held > ratio * max(after, 1e-12):
        return (f"validation residuals (distance RMS {held:.4g} mm) are {held / max(after, 1e-12):.0f}x "
                f"those of the fit ({after:.4g} mm): were the held-out data measured from the same, "
                "unmoved tracker stations and on the same robot and tool?")
    return None
