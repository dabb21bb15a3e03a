"""Provenance of a report: what ran, on what, with which software, when.

``robocal`` version, the command line, the SHA-256 of every input file (a
built-in robot is the TOML file shipped in ``model/robots``), the date (UTC)
and the versions of Python and of the numerical packages. Versions come from
the installed distributions' metadata, so nothing heavy is imported.
"""

import datetime
import hashlib
import platform
import shlex
from importlib import metadata, resources
from pathlib import Path

__all__ = ["provenance", "sha256_file", "robot_source", "PACKAGES"]

PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "qpsolvers", "matplotlib")


def _version(distribution):
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


def sha256_file(path, chunk=1 << 20):
    """Hex SHA-256 of the file at ``path`` and its size in bytes."""
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
            size += len(block)
    return digest.hexdigest(), size


def robot_source(name_or_path):
    """(label, path) of the robot file behind ``--robot``: a built-in name's packaged TOML, or the path."""
    from .robot_file import BUILT_IN_ROBOTS

    text = str(name_or_path)
    if text in BUILT_IN_ROBOTS:
        return f"robot {text} (built-in)", Path(str(resources.files("model.robots").joinpath(f"{text}.toml")))
    return "robot", Path(text)


def provenance(prog, argv, inputs):
    """The provenance block of a report.

    Parameters
    ----------
    prog : str
        ``python -m identify``, ``python -m doe`` ...
    argv : sequence of str
        The arguments after ``prog``.
    inputs : sequence of (str, path)
        Role and path of each input file (files that do not exist are skipped).

    Returns
    -------
    dict with ``robocal``, ``command``, ``date`` (ISO 8601, UTC), ``python``, ``packages``
    (name -> version) and ``inputs`` (list of ``{role, path, bytes, sha256}``).
    """
    files = []
    for role, path in inputs:
        if path is None or not Path(path).is_file():
            continue
        digest, size = sha256_file(path)
        files.append({"role": role, "path": str(path), "bytes": size, "sha256": digest})
    return {
        "robocal": _version("robocal"),
        "command": " ".join([prog, shlex.join(list(argv))]).strip(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "python": f"{platform.python_version()} ({platform.python_implementation()})",
        "packages": {name: _version(name) for name in PACKAGES},
        "inputs": files,
    }
