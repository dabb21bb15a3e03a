"""Shared command-line plumbing: one-line errors with exit status 2, whole-file writes."""

import argparse
import errno
import math
import os
import stat
import sys
import tempfile
from pathlib import Path

from .errors import RobocalError, UserError

__all__ = ["OneLineArgumentParser", "run_command", "write_robot_file", "write_text_atomic", "write_bytes_atomic", "write_files_atomic", "check_outputs",
           "robot_input", "parse_test_poses",            "parse_names", "parse_joint_values"]


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one stderr line and exit status 2 (SPEC, Errors)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} -h')\n")


def _silence_stdout():
    """Point file descriptor 1 at /dev/null so that the interpreter's final flush cannot fail."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def run_command(function, args, prog):
    """Call ``function(args)``; a :class:`UserError` becomes one stderr line and status 2.

    A closed pipe on stdout (``| head``) ends quietly with status 1; a stdout
    that cannot be written (``> /dev/full``: no space left) is one stderr
    line and status 2, never a traceback. Returns the process exit status.
    """
    try:
        status = function(args)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (``| head``): not an error of ours, and no traceback at exit.
        _silence_stdout()
        return 1
    except UserError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except RobocalError as e:
        # A numerical backend failed with no fallback (SolverError): one line, status 1, no traceback.
        print(f"{prog}: error: {e} (a numerical failure, not a mistake in the input as far as robocal can "
              "tell; please report it with the input files)", file=sys.stderr)
        return 1
    except OSError as e:
        if e.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EFBIG, errno.EROFS, errno.EBADF):
            raise
        _silence_stdout()
        # Suggest -o only to a command that has one and was not given it (else stdout held no output file).
        hint = ("give an output file with -o or free some space"
                if hasattr(args, "output") and args.output is None
                else "free some space or send the standard output elsewhere")
        print(f"{prog}: error: cannot write the standard output ({e.strerror or e}); {hint}", file=sys.stderr)
        return 2
    return 0 if status is None else int(status)


def write_robot_file(text, report, output=None):
    """A generated robot file to ``output`` (whole or not at all), its report on stdout; without
    ``output`` the file on stdout and the report on stderr (so the file can be piped)."""
    if output:
        write_text_atomic(output, text)
        print(report)
    else:
        sys.stdout.write(text)
        print(report, file=sys.stderr)


def write_text_atomic(path, text):
    """Write ``text`` to ``path`` whole or not at all (see :func:`write_bytes_atomic`)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def _file_mode(path):
    """Mode a new file gets under the current umask, or the mode of the file it replaces."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _writes_directly(path):
    """Whether ``path`` is written in place: an existing non-regular file (a device, a FIFO,
    ``/dev/stdout``) or anything under ``/dev`` or ``/proc``; such files cannot be replaced by a
    rename without destroying them (a device node would become a regular file)."""
    text = os.path.abspath(str(path))
    if text.startswith(("/dev/", "/proc/")):
        return True
    try:
        return not stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def write_bytes_atomic(path, data):
    """Write ``data`` to ``path`` whole or not at all.

    A regular file (or a new one) is written to a temporary file in its
    directory and renamed over it; a symbolic link is followed, so its target
    is written and the link stays. A non-regular file (a device, a FIFO,
    ``/dev/stdout``) is written directly, in place. The file gets the
    permissions an ordinary write would give it (``mkstemp``'s temporary is
    0600), or keeps those of the file it replaces.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path}: is a directory; give the name of the file to write")
    if _writes_directly(path):
        try:
            with open(path, "wb") as f:
                f.write(data)
        except OSError as e:
            raise UserError(f"{path}: cannot write ({e.strerror or e})") from None
        return
    target = Path(os.path.realpath(path))  # through symbolic links: write the file, keep the link
    directory = target.parent
    if not directory.is_dir():
        raise UserError(f"{path}: directory {path.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=directory)
    except OSError as e:
        raise UserError(f"{path}: cannot write ({e.strerror or e})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, _file_mode(target))
        os.replace(tmp, target)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise UserError(f"{path}: cannot write ({e.strerror or e})") from None
        raise


def write_files_atomic(files, directories=()):
    """Write every ``(path, text or bytes)`` whole, or leave everything as it was before the call.

    Each file is written by :func:`write_bytes_atomic`. ``directories`` are
    created first when missing (``--plots DIR``). When a later write fails,
    the files written before it are put back (removed when this call created
    them, else rewritten with their previous content) and the directories this
    call created are removed again.
    """
    created, written = [], []
    try:
        for directory in directories:
            directory = Path(directory)
            missing = []
            d = directory
            while not d.exists():
                missing.append(d)
                d = d.parent
            for d in reversed(missing):
                try:
                    d.mkdir()
                except OSError as e:
                    raise UserError(f"{directory}: cannot create the directory ({e.strerror or e})") from None
                created.append(d)
        for path, content in files:
            previous = None
            if not _writes_directly(path) and os.path.isfile(path):
                with open(path, "rb") as f:
                    previous = f.read()
            if isinstance(content, str):
                write_text_atomic(path, content)
            else:
                write_bytes_atomic(path, content)
            written.append((path, previous))
    except BaseException:
        for path, previous in reversed(written):
            try:
                if _writes_directly(path):
                    continue
                if previous is None:
                    os.unlink(os.path.realpath(path))
                else:
                    write_bytes_atomic(path, previous)
            except (OSError, UserError):
                pass
        for d in reversed(created):
            try:
                d.rmdir()
            except OSError:
                pass
        raise


def robot_input(name_or_path):
    """``("robot file", path)`` for a robot given as a file, None paths for a built-in name
    (an entry of :func:`check_outputs`'s inputs)."""
    from .robot_file import BUILT_IN_ROBOTS

    return ("robot file", None if str(name_or_path) in BUILT_IN_ROBOTS else name_or_path)


def _same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file, after resolving links (also when missing)."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def check_outputs(outputs, inputs=()):
    """One-line errors, before any work, for outputs that cannot or must not be written.

    Parameters
    ----------
    outputs : sequence of (flag, path)
        The files the command will write (``("-o", "result.json")``); None paths are skipped.
    inputs : sequence of (what, path)
        The files it reads (``("measurement file", "meas.csv")``); None paths are skipped.

    Raises
    ------
    UserError
        An output that is a directory, lies in a directory that does not
        exist, is one of the inputs (same file after resolving links: writing
        it would destroy the data; compensating a targets file in place would
        correct it twice on the next run), or is named by two output flags.
    """
    outputs = [(flag, path) for flag, path in outputs if path is not None]
    inputs = [(what, path) for what, path in inputs if path is not None]
    for flag, out in outputs:
        path = Path(out)
        if path.is_dir():
            raise UserError(f"{flag} {out}: is a directory; give the name of the file to write")
        if not _writes_directly(path):
            directory = Path(os.path.realpath(path)).parent
            if not directory.is_dir():
                raise UserError(f"{flag} {out}: directory {path.parent} does not exist")
        for what, source in inputs:
            if _same_file(path, source):
                raise UserError(f"{flag} {out}: is the {what} being read; writing it would destroy "
                                "the input: give another file name")
    for i, (flag_a, a) in enumerate(outputs):
        for flag_b, b in outputs[i + 1:]:
            if not _writes_directly(a) and _same_file(a, b):
                raise UserError(f"{flag_a} {a} and {flag_b} {b} name the same file; give two different names")


def parse_names(text):
    """``a,b,c`` -> tuple of names (empty string -> empty tuple)."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def parse_test_poses(texts, robot, units=None):
    """``--test-pose`` values (repeatable) -> array (K, n_joints) [deg or mm], converted from the
    ``--angle-unit`` / ``--length-unit`` given and checked for radians first (a test pose in radians
    would otherwise be answered "near a singularity" or "outside the box")."""
    import numpy as np

    from .units import InputUnits

    units = InputUnits() if units is None else units
    q = units.joints_to_spec(np.array([parse_joint_values(t, robot.n_joints) for t in texts]), robot)
    units.check_radians(q, robot, "--test-pose " + " ".join(texts))
    return q


def parse_joint_values(text, n_joints=None, what="--test-pose"):
    """``-45,20`` -> tuple of floats [deg or mm]; checks the count when ``n_joints`` is given."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{what} {text!r}: expected comma-separated joint values in deg") from None
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"{what} {text!r}: joint values must be finite numbers in deg")
    from .ranges import MAX_JOINT_DEG

    if any(abs(v) > MAX_JOINT_DEG for v in values):
        raise UserError(f"{what} {text!r}: a joint value beyond {MAX_JOINT_DEG:g} in magnitude is not physically "
                        "sensible")
    if n_joints is not None and len(values) != n_joints:
        raise UserError(f"{what} {text!r}: expected {n_joints} joint values, got {len(values)}")
    return values
