"""Bounds on parameter deviations: the robot file's, overridden by ``--bounds FILE``.

A bounds file is TOML, one ``name = [lo, hi]`` per line, on the deviation
(estimate - nominal) in the parameter's unit (mm or deg).
"""

import math
import tomllib
from pathlib import Path

import numpy as np

from model.errors import DataFileError, UnknownParameterError, UserError

__all__ = ["read_bounds", "parameter_bounds", "bound_vectors"]


def read_bounds(path, robot):
    """Read a bounds TOML file: mapping name -> (lo, hi) [mm or deg] on deviations."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "no such bounds file")
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise DataFileError(path, f"cannot be read ({e})") from e
    except tomllib.TOMLDecodeError as e:
        raise DataFileError(path, f"not valid TOML ({e}); expected lines name = [lo, hi]") from e
    out = {}
    for name, value in document.items():
        if name not in robot.parameter_names:
            raise DataFileError(path, f"{name!r} is not a parameter of robot {robot.name} "
                                      f"(its parameters: {', '.join(robot.parameter_names)})")
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise DataFileError(path, f"{name}: expected [lo, hi] (two numbers, deviation in "
                                      f"{robot.parameter_units[robot.parameter_index(name)]})")
        lo, hi = float(value[0]), float(value[1])
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise DataFileError(path, f"{name}: bounds [{lo:g}, {hi:g}] must satisfy lo <= hi")
        from model.ranges import MAX_JOINT_DEG, MAX_MODEL_LENGTH_MM

        unit = robot.parameter_units[robot.parameter_index(name)]
        limit = MAX_MODEL_LENGTH_MM if unit == "mm" else MAX_JOINT_DEG if unit == "deg" else 1e6
        for v in (lo, hi):
            if math.isfinite(v) and abs(v) > limit:   # +-inf means unbounded
                raise DataFileError(path, f"{name}: bound {v:g} {unit} is not physically sensible (at most "
                                          f"{limit:g} {unit} in magnitude; use inf for no bound)")
        out[name] = (lo, hi)
    return out


def parameter_bounds(robot, bounds=None):
    """The robot file's bounds updated by ``bounds`` (mapping name -> (lo, hi)), checked."""
    merged = dict(robot.parameter_bounds)
    for name, pair in (bounds or {}).items():
        if name not in robot.parameter_names:
            raise UnknownParameterError(name, robot.parameter_names)
        lo, hi = (float(v) for v in pair)
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise UserError(f"bounds on {name}: [{lo:g}, {hi:g}] must satisfy lo <= hi")
        merged[name] = (lo, hi)
    return merged


def bound_vectors(unknowns, bounds):
    """Lower and upper bounds on x (deviations of the parameters; nuisance unbounded)."""
    lower = np.full(unknowns.size, -np.inf)
    upper = np.full(unknowns.size, np.inf)
    for k, name in enumerate(unknowns.parameter_names):
        if name in bounds:
            lower[k], upper[k] = bounds[name]
    return lower, upper
