"""Exception tree shared by robocal's packages.

Every user mistake is a :class:`UserError`: the command-line front ends catch
it, print its one-line message on stderr and exit with status 2.
"""

__all__ = [
    "RobocalError",
    "UserError",
    "RobotFileError",
    "UnknownParameterError",
    "UnknownRobotError",
    "DataFileError",
    "IdentifiabilityError",
    "SolverError",
    "OutlierError",
]


class RobocalError(Exception):
    """Base class of every error raised by robocal."""


class UserError(RobocalError):
    """A mistake in the user's input: reported in one line, exit status 2."""


class UnknownRobotError(UserError):
    """A robot name that is neither built in nor an existing file."""


class RobotFileError(UserError):
    """A robot (TOML) file that does not follow SPEC's schema.

    Carries the file and the offending key so the message can name both.
    """

    def __init__(self, path, key, message):
        self.path = str(path)
        self.key = key
        self.message = message
        super().__init__(f"{self.path}: {key}: {message}")


class UnknownParameterError(UserError):
    """A parameter name that the robot model does not have."""

    def __init__(self, name, known):
        self.name = name
        self.known = tuple(known)
        super().__init__(
            f"unknown parameter {name!r}; the model's parameters are: {', '.join(self.known)}"
        )


class DataFileError(UserError):
    """A measurement, plan, target or bounds file that cannot be used.

    ``line`` is 1-based, or None when the problem concerns the whole file.
    """

    def __init__(self, path, message, line=None):
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class IdentifiabilityError(UserError):
    """Data or a plan that cannot identify some parameters.

    ``names`` lists the unknowns (or one dependent combination) concerned.
    """

    def __init__(self, message, names=()):
        self.names = tuple(names)
        super().__init__(message)


class SolverError(RobocalError):
    """A numerical backend failed and no fallback succeeded."""


class OutlierError(UserError):
    """Too many measured points look like gross errors: the data or the model is wrong (exit 2)."""
