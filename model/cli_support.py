"""Shared command-line plumbing: one-line errors with exit status 2, whole-file writes."""

import math
import argparse
import os
import sys
import tempfile
from pathlib import Path

from .errors import UserError

__all__ = ["OneLineArgumentParser", "run_command", "write_text_atomic", "write_bytes_atomic", "write_files_atomic", "parse_names", "parse_joint_values"]


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one stderr line and exit status 2 (SPEC, Errors)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} -h')\n")


def run_command(function, args, prog):
    """Call ``function(args)``; a :class:`UserError` becomes one stderr line and status 2.

    Returns the process exit status.
    """
    try:
        status = function(args)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (``| head``): not an error of ours, and no traceback at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except UserError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    return 0 if status is None else int(status)


def write_text_atomic(path, text):
    """Write ``text`` to ``path`` whole or not at all (temporary file + rename)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def _file_mode(path):
    """Mode a new file gets under the current umask, or the mode of the file it replaces."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_bytes_atomic(path, data):
    """Write ``data`` to ``path`` whole or not at all (temporary file + rename).

    The file gets the permissions an ordinary write would give it (``mkstemp``'s
    temporary is 0600), or keeps those of the file it replaces.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise UserError(f"{path}: directory {directory} does not exist")
    if path.is_dir():
        raise UserError(f"{path}: is a directory; give the name of the file to write")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=directory)
    except OSError as e:
        raise UserError(f"{path}: cannot write ({e.strerror or e})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise UserError(f"{path}: cannot write ({e.strerror or e})") from None
        raise


def write_files_atomic(files):
    """Write every ``(path, text)`` whole, or leave the files as they were before the call.

    Each file is written by :func:`write_text_atomic`; when a
    later one fails, the files written before it are put back: removed when
    this call created them, else rewritten with their previous content.
    """
    written = []
    try:
        for path, text in files:
            previous = None
            if os.path.isfile(path):
                with open(path, newline="") as f:
                    previous = f.read()
            write_text_atomic(path, text)
            written.append((path, previous))
    except BaseException:
        for path, previous in reversed(written):
            try:
                if previous is None:
                    os.unlink(path)
                else:
                    write_text_atomic(path, previous)
            except (OSError, UserError):
                pass
        raise


def parse_names(text):
    """``a,b,c`` -> tuple of names (empty string -> empty tuple)."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def parse_joint_values(text, n_joints=None, what="--test-pose"):
    """``-45,20`` -> tuple of floats [deg or mm]; checks the count when ``n_joints`` is given."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{what} {text!r}: expected comma-separated joint values in deg") from None
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"{what} {text!r}: joint values must be finite numbers in deg")
    if n_joints is not None and len(values) != n_joints:
        raise UserError(f"{what} {text!r}: expected {n_joints} joint values, got {len(values)}")
    return values
