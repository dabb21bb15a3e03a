"""Physically sensible ranges of the numbers a user gives (robot files, data files, flags).

A number outside its range is a mistake (a typo, ``1e308``, another unit), and
letting it through ends in overflow, a singular matrix or a NaN file far from
its cause. Each range is generous: an order of magnitude or more beyond any
industrial robot, tracker or work cell.
"""

import math

from .errors import UserError

__all__ = ["MAX_MODEL_LENGTH_MM", "MAX_JOINT_DEG", "MAX_COORDINATE_MM", "MAX_SIGMA_MM", "MAX_DEVIATION_DEG",
           "MIN_SAMPLES", "check_number", "joint_range", "check_joint_values", "check_coordinates"]

#: largest length in a robot model (link, tool point, work cell, prismatic stroke) [mm]: 100 m.
MAX_MODEL_LENGTH_MM = 1e5
#: largest revolute joint value, limit or fixed rotation [deg]: ten turns.
MAX_JOINT_DEG = 3600.0
#: largest measured coordinate [mm]: 1 km from the tracker (trackers reach about 80 m).
MAX_COORDINATE_MM = 1e6
#: largest noise std, deviation std or target accuracy [mm].
MAX_SIGMA_MM = 100.0
#: largest simulated angular deviation std [deg].
MAX_DEVIATION_DEG = 10.0
#: fewest parametric-bootstrap samples for a 95 % interval: 1/0.025 puts one sample beyond each end.
MIN_SAMPLES = 40


def check_number(value, limit, what, unit, *, positive=False, nonnegative=False):
    """``float(value)``, or a :class:`UserError` naming ``what`` when it is not finite, or its
    magnitude exceeds ``limit`` [``unit``], or (``positive``) it is not > 0, or (``nonnegative``) < 0."""
    v = float(value)
    if not math.isfinite(v):
        raise UserError(f"{what}: {value!r} is not a finite number")
    if abs(v) > limit:
        raise UserError(f"{what}: {v:g} {unit} is not physically sensible (at most {limit:g} {unit} in "
                        "magnitude); check the value and its unit")
    if positive and not v > 0:
        raise UserError(f"{what}: {v:g} {unit}: expected a value > 0")
    if nonnegative and v < 0:
        raise UserError(f"{what}: {v:g} {unit}: expected a value >= 0")
    return v


def joint_range(joint_type):
    """(largest magnitude, unit) of a joint value: revolute [deg] or prismatic [mm]."""
    return (MAX_JOINT_DEG, "deg") if joint_type == "revolute" else (MAX_MODEL_LENGTH_MM, "mm")


def check_joint_values(q, robot, source, lines=None):
    """A :class:`~model.errors.DataFileError` naming the first row (1-based file ``lines``) whose joint
    value [deg or mm] exceeds :func:`joint_range` of its joint."""
    import numpy as np

    from .errors import DataFileError

    q = np.atleast_2d(np.asarray(q, dtype=float))
    limits = np.array([joint_range(t)[0] for t in robot.joint_types])
    bad = np.abs(q) > limits
    if np.any(bad):
        r, k = (int(v[0]) for v in np.nonzero(bad))
        limit, unit = joint_range(robot.joint_types[k])
        raise DataFileError(source, f"q{k + 1} = {q[r, k]:g} {unit} is not a physically sensible joint value "
                                    f"(at most {limit:g} {unit} in magnitude)",
                            None if lines is None else lines[r])


def check_coordinates(xyz, source, lines=None, what="x,y,z"):
    """A :class:`~model.errors.DataFileError` naming the first row whose coordinate [mm] exceeds
    :data:`MAX_COORDINATE_MM` in magnitude."""
    import numpy as np

    from .errors import DataFileError

    xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
    bad = np.abs(xyz) > MAX_COORDINATE_MM
    if np.any(bad):
        r, k = (int(v[0]) for v in np.nonzero(bad))
        raise DataFileError(source, f"{what[2 * k] if what == 'x,y,z' else what} = {xyz[r, k]:g} mm is not a "
                                    f"physically sensible coordinate (at most {MAX_COORDINATE_MM:g} mm from the "
                                    "tracker); check the value and --length-unit", None if lines is None else lines[r])
