r"""Units of the files a user gives: ``--length-unit mm|m|cm|in`` and ``--angle-unit deg|rad``.

Everything inside robocal is in mm and degrees (SPEC). A file in other units
is converted on reading,

.. math:: v_{mm} = f_L\, v, \qquad q_{deg} = f_A\, q,

with :math:`f_L` the millimetres per length unit (prismatic joint values are
lengths too) and :math:`f_A` the degrees per angle unit. Joint values that look
like radians (every revolute value within :math:`\pm 2\pi`, not all zero) are
an error naming ``--angle-unit rad``, unless the user said ``--angle-unit``
explicitly (``deg`` then silences the check: a home target of small angles is
legitimate). Coordinates that look like another length unit are an error
naming ``--length-unit`` (:mod:`identify.plausibility` measures the scale).
"""

import math
from dataclasses import dataclass

import numpy as np

from .errors import UserError

__all__ = ["LENGTH_UNITS", "ANGLE_UNITS", "InputUnits", "radians_message", "add_unit_arguments",
           "units_from_args"]

#: millimetres per unit.
LENGTH_UNITS = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "in": 25.4}
#: degrees per unit.
ANGLE_UNITS = {"deg": 1.0, "rad": 180.0 / math.pi}


@dataclass(frozen=True)
class InputUnits:
    """The units of an input file: ``length`` (a key of :data:`LENGTH_UNITS`) and ``angle``
    (a key of :data:`ANGLE_UNITS`, or None: degrees, with the radians check on)."""

    length: str = "mm"
    angle: str | None = None

    def __post_init__(self):
        if self.length not in LENGTH_UNITS:
            raise UserError(f"--length-unit {self.length!r}: expected one of {', '.join(LENGTH_UNITS)}")
        if self.angle is not None and self.angle not in ANGLE_UNITS:
            raise UserError(f"--angle-unit {self.angle!r}: expected one of {', '.join(ANGLE_UNITS)}")

    @property
    def length_factor(self):
        """Millimetres per length unit."""
        return LENGTH_UNITS[self.length]

    @property
    def angle_factor(self):
        """Degrees per angle unit."""
        return ANGLE_UNITS[self.angle or "deg"]

    @property
    def is_spec(self):
        """True for mm and degrees (nothing to convert)."""
        return self.length == "mm" and (self.angle or "deg") == "deg"

    def joint_factors(self, robot):
        """Per joint, SPEC units per file unit: the angle factor (revolute) or the length factor
        (prismatic); shape (n_joints,)."""
        return np.array([self.angle_factor if t == "revolute" else self.length_factor
                         for t in robot.joint_types])

    def joints_to_spec(self, q, robot):
        """Joint values of the file -> deg (revolute) and mm (prismatic)."""
        q = np.asarray(q, dtype=float)
        return q if self.is_spec else q * self.joint_factors(robot)

    def joints_from_spec(self, q, robot):
        """deg / mm -> the file's units (to write corrected joints as they were given)."""
        q = np.asarray(q, dtype=float)
        return q if self.is_spec else q / self.joint_factors(robot)

    def lengths_to_spec(self, xyz):
        """Lengths of the file -> mm."""
        xyz = np.asarray(xyz, dtype=float)
        return xyz if self.length == "mm" else xyz * self.length_factor

    def check_radians(self, q, robot, source):
        """A :class:`UserError` when ``q`` (deg after conversion) looks like radians and the user did
        not give ``--angle-unit``."""
        if self.angle is not None:
            return
        message = radians_message(q, robot, source)
        if message:
            raise UserError(message)


def radians_message(q, robot, source):
    r"""The "looks like radians" message for joint values ``q`` [deg or mm], or None.

    Joint values look like radians when every revolute joint value lies within
    :math:`\pm 2\pi` and not all are zero (one row is enough: a test pose or a
    one-row targets file in radians is the same mistake).

    Parameters
    ----------
    q : array, shape (K, n_joints) or (n_joints,), [deg or mm]
    robot : Robot
        Gives the joint types (prismatic joints are in mm and not looked at).
    source : str
        File name or flag, for the message.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    revolute = [k for k, t in enumerate(robot.joint_types) if t == "revolute"]
    if not revolute or q.ndim != 2 or q.shape[0] < 1 or q.shape[1] != robot.n_joints:
        return None
    qr = np.abs(q[:, revolute])
    if 0.0 < qr.max() <= 2.0 * np.pi + 1e-9:
        return (f"{source}: every revolute joint value lies within +-2 pi (largest {qr.max():.3g}): they look "
                "like radians; give --angle-unit rad to convert them (or --angle-unit deg if they are degrees)")
    return None


def add_unit_arguments(parser, what="the input files"):
    """``--length-unit`` and ``--angle-unit`` on a command that reads measurements, plans, candidates
    or targets."""
    parser.add_argument("--length-unit", default="mm", choices=tuple(LENGTH_UNITS),
                        help=f"length unit of {what} (default mm; converted on reading)")
    parser.add_argument("--angle-unit", default=None, choices=tuple(ANGLE_UNITS),
                        help=f"joint angle unit of {what} (default deg, with a check for radians; "
                             "an explicit deg turns the check off)")


def units_from_args(args):
    """The :class:`InputUnits` of parsed flags (defaults when the command has none)."""
    return InputUnits(getattr(args, "length_unit", "mm") or "mm", getattr(args, "angle_unit", None))
