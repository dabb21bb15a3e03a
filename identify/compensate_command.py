"""``python -m identify compensate TARGETS.csv --result result.json [-o out.csv] ...`` (SPEC v2).

TARGETS.csv has a header (``#`` lines are comments) with either the joint
columns ``q1..qN`` (deg, the robot's joint count) or Cartesian TCP targets
``x,y,z`` (mm) with the orientation columns of one convention
(:mod:`model.orientation`: ``a,b,c``, ``w,p,r``, ``qw,qx,qy,qz``, ``rx,ry,rz``),
optionally with ``q1..qN`` too (they choose the branch). Other columns (an id,
``repeats``...) are copied through. The output has the same columns with the
corrected ones replaced (``--output joints``: ``q1..qN``; ``--output cartesian``:
``x,y,z`` and the orientation columns, and ``q1..qN`` when present; missing ones
appended), followed by ``error`` (predicted RMS TCP error left, mm), ``dq_max``
(largest joint change against the nominal solution, deg) and ``status``.
"""

import csv
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.cli_support import check_outputs, write_text_atomic
from model.errors import DataFileError, UserError

__all__ = ["run", "read_targets", "read_result", "read_program", "Program"]

PROG = "python -m identify compensate"
#: A joint change above this [deg] (near a singularity) is warned about.
WARN_DQ_DEG = 1.0
#: Output columns this command adds (dropped from the input when present).
ADDED_COLUMNS = ("error", "dq_max", "status")


def read_result(path):
    """The :class:`~identify.compensate.CalibratedModel` of a result.json (or truth.json)."""
    from .compensate import model_from_result

    from .report import read_result_document

    path = Path(path)
    document = read_result_document(path)
    model = model_from_result(document, str(path))
    from .plausibility import result_refusal

    refusal = result_refusal(document, model.nominal, model.deviations, model.tool_points)
    if refusal:
        raise DataFileError(path, f"cannot compensate with this result: {refusal}")
    if model.covariance is None:
        raise DataFileError(path, "missing key 'covariance': the predicted error needs the "
                                  "identification's covariance; rerun python -m identify")
    return model


def with_payload(model, text):
    """The calibrated model with the production payload ``KG[,X,Y,Z]`` (kg; mm in F) for its compliance."""
    import dataclasses

    from model.errors import UserError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (1, 4) or not all(np.isfinite(values)) or values[0] < 0:
        raise UserError(f"--payload {text!r}: expected KG[,X,Y,Z]: a mass >= 0 kg and its centre of mass "
                        "in the flange frame (mm)")
    ng = model.nominal.nongeometric
    if ng is None or not ng.gravity_joints:
        raise UserError("--payload: the identified model has no gravity compliance; a payload changes nothing")
    if ng.lumped:
        raise UserError("--payload: the robot file has no link masses, so its compliance coefficients are lumped "
                        "and hold only for the calibration payload; add masses = [...] to the robot file's "
                        "[nongeometric] table to compensate another payload")
    com = values[1:] if len(values) == 4 else (0.0, 0.0, 0.0)
    return dataclasses.replace(model, nominal=model.nominal.replace(nongeometric=ng.with_payload(values[0], com)))


def read_targets(path, robot, units=None):
    """Header, rows (list of cells), their 1-based lines, and q (K, n_joints) [deg or mm] (converted
    from ``units``, :class:`model.units.InputUnits`, and checked for radians: also a one-row file)."""
    from model.joint_table import read_joint_table
    from model.units import InputUnits

    units = InputUnits() if units is None else units
    table = read_joint_table(path, robot, "targets", "target rows")
    q = units.joints_to_spec(table.q, robot)
    units.check_radians(q, robot, str(path))
    return table.header, table.rows, table.lines, q


@dataclass(frozen=True, eq=False)
class Program:
    """A targets file.

    Attributes
    ----------
    header : list of str
    rows : list of list of str
    lines : list of int (1-based line of each row)
    q : array, shape (K, n_joints), [deg or mm], or None (no joint columns)
    xyz : array, shape (K, 3), [mm], or None (joint targets)
    orientation : array, shape (K, n_columns), or None
    convention : str or None
    problems : list of str
        Per row, why it cannot be used (``""`` when it can).
    """

    header: list
    rows: list
    lines: list
    q: np.ndarray | None
    xyz: np.ndarray | None
    orientation: np.ndarray | None
    convention: str | None
    problems: list

    @property
    def cartesian(self):
        return self.xyz is not None


def read_program(path, robot, orientation=None, units=None):
    """Read TARGETS.csv: joint targets (as before) or Cartesian targets (module docstring).

    Header defects are a :class:`DataFileError`; a row whose cells are not finite numbers,
    or whose orientation is unusable (zero quaternion, radian-looking angles), is
    reported in ``problems`` (the caller decides whether that ends the command).
    """
    from model.orientation import ORIENTATION_COLUMNS, convention_from_header, orientation_problems

    from model.csv_rows import csv_rows, read_data_text

    path = Path(path)
    text = read_data_text(path, "targets file")

    table = csv_rows(text, path)
    if not table:
        raise DataFileError(path, "empty targets file; expected a header with q1..qN or x,y,z and orientation")
    line, header = table[0]
    repeated = sorted({h for h in header if h and header.count(h) > 1})
    if repeated:
        raise DataFileError(path, f"column {repeated[0]!r} appears twice in the header; which one holds the "
                                  "values is ambiguous: remove or rename one", line)
    if not all(c in header for c in ("x", "y", "z")):
        if any(c in header for c in ("x", "y", "z")):
            missing = [c for c in ("x", "y", "z") if c not in header]
            raise DataFileError(path, f"header lacks column(s) {','.join(missing)} of a Cartesian target", line)
        header, rows, lines, q = read_targets(path, robot, units)
        return Program(header, rows, lines, q, None, None, None, [""] * len(rows))
    try:
        convention = convention_from_header(header, orientation)
    except ValueError as e:
        raise DataFileError(path, str(e), line) from None
    joint_names = [f"q{k}" for k in range(1, robot.n_joints + 1)]
    present = [c for c in joint_names if c in header]
    if present and len(present) != len(joint_names):
        missing = [c for c in joint_names if c not in header]
        raise DataFileError(path, f"header lacks column(s) {','.join(missing)}: joint columns of a Cartesian "
                                  f"target choose the branch and need all {robot.n_joints} joints", line)
    extra_q = [h for h in header if h.startswith("q") and h[1:].isdigit() and h not in joint_names]
    if extra_q:
        raise DataFileError(path, f"column(s) {','.join(extra_q)}: robot {robot.name} has only "
                                  f"{robot.n_joints} joints", line)
    names = ["x", "y", "z", *ORIENTATION_COLUMNS[convention], *(joint_names if present else [])]
    cols = [header.index(c) for c in names]
    rows, lines, values, problems = [], [], [], []
    for line, r in table[1:]:
        if len(r) != len(header):
            raise DataFileError(path, f"expected {len(header)} cells, got {len(r)}", line)
        rows.append(r)
        lines.append(line)
        try:
            v = [float(r[c]) for c in cols]
        except ValueError:
            bad = next(names[i] for i, c in enumerate(cols) if not _is_number(r[c]))
            values.append([math.nan] * len(cols))
            problems.append(f"column {bad}: {r[header.index(bad)]!r} is not a number")
            continue
        values.append(v)
        problems.append("" if all(math.isfinite(x) for x in v) else "values must be finite numbers")
    if not rows:
        raise DataFileError(path, "no target rows")
    values = np.array(values, dtype=float)
    n_o = len(ORIENTATION_COLUMNS[convention])
    orientation_values = values[:, 3:3 + n_o]
    usable = np.array([not p for p in problems])
    if np.any(usable):
        checked = orientation_problems(orientation_values[usable], convention)
        for k, message in zip(np.flatnonzero(usable), checked):
            problems[k] = message
    from model.units import InputUnits

    units = InputUnits() if units is None else units
    q = units.joints_to_spec(values[:, 3 + n_o:], robot) if present else None
    if q is not None and np.all(np.isfinite(q)):
        units.check_radians(q, robot, str(path))
    return Program(header, rows, lines, q, units.lengths_to_spec(values[:, :3]), orientation_values, convention,
                   problems)


def _is_number(cell):
    try:
        float(cell)
        return True
    except ValueError:
        return False


def _frame_option(text, flag, size):
    """Comma-separated floats of ``flag`` (``size`` of them, finite)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != size or not all(math.isfinite(v) for v in values):
        what = "X,Y,Z (mm)" if size == 3 else "X,Y,Z,RX,RY,RZ (mm, rotation vector in deg)"
        raise UserError(f"{flag} {text!r}: expected {what}")
    return values


def _tool_and_user_frames(args):
    """(production ToolFrame or None, user frame (R, t [mm]) or None) from the flags."""
    from model.inverse_kinematics import ToolFrame
    from model.orientation import frame_from_xyz_rotvec

    tcp = getattr(args, "tcp", None)
    tool_frame = getattr(args, "tool_frame", None)
    if tcp is not None and tool_frame is not None:
        raise UserError("--tcp and --tool-frame: give one (--tool-frame includes the TCP)")
    production = None
    if tool_frame is not None:
        R, t = frame_from_xyz_rotvec(_frame_option(tool_frame, "--tool-frame", 6))
        production = ToolFrame(R, t)
    elif tcp is not None:
        production = ToolFrame.at(_frame_option(tcp, "--tcp", 3))
    user = getattr(args, "user_frame", None)
    user = frame_from_xyz_rotvec(_frame_option(user, "--user-frame", 6)) if user is not None else None
    return production, user


def _fmt(v, digits=9):
    return f"{v + 0.0:.{digits}f}"     # + 0.0: never "-0.000..."


def run(args):
    from model.units import units_from_args

    from .compensate import OK, CompensationOptions, TargetError, compensate, compensate_poses, predicted_tcp_error

    check_outputs([("-o", args.output)], [("targets file", args.targets), ("result file", args.result)])
    output_mode = getattr(args, "output_mode", "joints")
    keep_going = getattr(args, "keep_going", False)
    production, user = _tool_and_user_frames(args)
    model = read_result(args.result)
    if getattr(args, "payload", None) is not None:
        model = with_payload(model, args.payload)
    robot = model.nominal
    units = units_from_args(args)
    program = read_program(args.targets, robot, getattr(args, "orientation", None), units)
    status = [p or OK for p in program.problems]
    tool_nominal, _ = model.tool_frames(production)
    options = CompensationOptions(position_only=args.position_only, production_tool=production,
                                  keep_going=keep_going)

    def refuse_first_failure():
        bad = [k for k, s in enumerate(status) if s != OK]
        if bad and not keep_going:
            raise DataFileError(args.targets, status[bad[0]], program.lines[bad[0]])

    refuse_first_failure()
    try:
        if program.cartesian:
            convention = program.convention
            R_goal, p_goal = _goal_poses(program, status, user)
            q_nominal = _nominal_joints(robot, tool_nominal, R_goal, p_goal, program, status, keep_going)
            refuse_first_failure()
            result = compensate_poses(model, R_goal, p_goal, q_nominal, options, status=status)
        else:
            convention = getattr(args, "orientation", None)
            if user is not None:
                raise UserError("--user-frame applies to Cartesian targets (x,y,z and orientation columns); "
                                f"{args.targets} has joint targets")
            if output_mode == "cartesian" and convention is None:
                raise UserError("--output cartesian with joint targets: choose the columns to write with "
                                "--orientation abc|wpr|quat|rotvec")
            result = compensate(model, program.q, options)
    except TargetError as e:
        raise DataFileError(args.targets, e.message, program.lines[e.row]) from None
    ok = result.ok
    error = np.full(len(ok), np.nan)
    if np.any(ok):
        error[ok] = predicted_tcp_error(model, result.q[ok], tcp=None if production is None else production.origin)
    _warn_large_changes(args.targets, program.lines, result.dq_max, ok)
    corrected = _corrected_columns(robot, result.q, tool_nominal, user, convention, output_mode, program, units)
    text = _program_csv(program, corrected, ok, error, result.dq_max, result.status)
    n_failed = int(np.sum(~ok))
    if n_failed:
        print(f"{PROG}: warning: {args.targets}: {n_failed} of {len(ok)} target(s) could not be corrected "
              "(see the status column; their corrected cells are empty)", file=sys.stderr)
    if args.output:
        write_text_atomic(args.output, text)
        span = f"; predicted TCP error {np.min(error[ok]):.4f} to {np.max(error[ok]):.4f} mm" if np.any(ok) else ""
        print(f"{args.output}: {int(np.sum(ok))} corrected target(s){span}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def _goal_poses(program, status, user):
    """Tool-frame goals in the robot base frame: R (K, 3, 3), p (K, 3) [mm] (identity for unusable rows)."""
    from model.orientation import rotation_from_orientation

    from .compensate import OK

    K = len(program.rows)
    usable = np.array([s == OK for s in status])
    R = np.tile(np.eye(3), (K, 1, 1))
    p = np.zeros((K, 3))
    R[usable] = rotation_from_orientation(program.orientation[usable], program.convention)
    p[usable] = program.xyz[usable]
    if user is not None:
        R_user, t_user = user
        R, p = R_user @ R, t_user + p @ R_user.T
    return R, p


def _nominal_joints(robot, tool, R_goal, p_goal, program, status, keep_going):
    """The nominal robot's joints at each goal (what the controller would do), on the branch of the
    joint columns or of the program's continuity; unreachable rows are marked in ``status``.
    A robot that cannot orient its tool (fewer than 6 joints) is matched in position."""
    from model.inverse_kinematics import branch_solutions

    from .compensate import OK, generic_rank

    q = np.zeros((len(status), robot.n_joints))
    rows = np.flatnonzero([s == OK for s in status])
    if rows.size:
        hints = None if program.q is None else program.q[rows]
        sol = branch_solutions(robot, tool, R_goal[rows], p_goal[rows], hints=hints,
                               position_only=generic_rank(robot, False) < 6, stop_on_failure=not keep_going)
        q[rows] = np.where(sol.converged[:, None], sol.q, 0.0)
        for k in rows[~sol.converged]:
            status[k] = "out of reach: the nominal robot has no solution within the joint limits"
    return q


def _corrected_columns(robot, q, tool_nominal, user, convention, output_mode, program, units=None):
    """Column name -> formatted cells of the corrected values (joints, or the pose for the nominal
    controller: nominal forward kinematics of ``q`` with the nominal tool, in the user frame), in the
    units of the targets file (``units``: joints and x,y,z as ``--angle-unit``/``--length-unit`` say)."""
    from model.units import InputUnits

    units = InputUnits() if units is None else units
    from model.orientation import ORIENTATION_COLUMNS, orientation_from_rotation

    corrected = {}
    if output_mode == "cartesian":
        R_F, o_F = robot.flange_pose(q)
        R, p = R_F @ tool_nominal.rotation, o_F + R_F @ tool_nominal.origin
        if user is not None:
            R_user, t_user = user
            R, p = R_user.T @ R, (p - t_user) @ R_user
        angles = orientation_from_rotation(R, convention)
        digits = 12 if convention == "quat" else 9
        for i, c in enumerate("xyz"):
            corrected[c] = [_fmt(v) for v in p[:, i] / units.length_factor]
        for i, c in enumerate(ORIENTATION_COLUMNS[convention]):
            corrected[c] = [_fmt(v, digits) for v in angles[:, i]]
        if program.cartesian and program.q is None:
            return corrected          # no joint columns to update
    q = units.joints_from_spec(q, robot)
    for j in range(robot.n_joints):
        corrected[f"q{j + 1}"] = [_fmt(v) for v in q[:, j]]
    return corrected


def _program_csv(program, corrected, ok, error, dq_max, status):
    """The output CSV: the input's columns with the corrected ones replaced (missing ones appended),
    then error, dq_max, status; a failed row keeps its other cells, its corrected cells empty."""
    from .compensate import OK

    header = [h for h in program.header if h not in ADDED_COLUMNS]
    out_header = header + [c for c in corrected if c not in header]
    position = {h: i for i, h in enumerate(program.header)}
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(out_header + list(ADDED_COLUMNS))
    for k, cells in enumerate(program.rows):
        out = [(corrected[h][k] if ok[k] else "") if h in corrected else cells[position[h]] for h in out_header]
        out += [f"{error[k]:.6f}", f"{dq_max[k]:.6f}", OK] if ok[k] else ["", "", status[k]]
        writer.writerow(out)
    return buf.getvalue()


def _warn_large_changes(path, lines, dq_max, ok, listed=5):
    """One warning line naming the rows whose joints change by more than WARN_DQ_DEG."""
    big = np.flatnonzero(ok & (dq_max > WARN_DQ_DEG))
    if big.size == 0:
        return
    named = ", ".join(f"line {lines[k]} ({dq_max[k]:.2f} deg)" for k in big[:listed])
    more = f" and {big.size - listed} more" if big.size > listed else ""
    print(f"{PROG}: warning: {path}: {big.size} target(s) need a joint change above {WARN_DQ_DEG:g} deg, "
          f"(near a singularity, or large deviations): {named}{more}; check them before running", file=sys.stderr)
