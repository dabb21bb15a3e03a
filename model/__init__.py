"""robocal.model: serial-robot geometry for calibration.

Robots from SPEC's TOML files, vectorized kinematics and analytic Jacobians,
and generation of complete and irreducible parameter sets.
"""

from .chain import ChainElement
from .errors import (DataFileError, IdentifiabilityError, RobocalError, RobotFileError,
                     SolverError, UnknownParameterError, UnknownRobotError, UserError)
from .robot import Robot
from .robot_file import BUILT_IN_ROBOTS, dump_robot_toml, load_robot, robot_from_dict, robot_to_dict

__all__ = [
    "BUILT_IN_ROBOTS", "ChainElement", "DataFileError", "IdentifiabilityError", "RobocalError",
    "Robot", "RobotFileError", "SolverError", "UnknownParameterError", "UnknownRobotError",
    "UserError", "dump_robot_toml", "load_robot", "robot_from_dict", "robot_to_dict",
]
