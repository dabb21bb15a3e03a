"""Measurement sets: SPEC's measurement CSV in memory, read and validated.

``config,q1..qN,point,x,y,z[,station]``: one row per measured reference point.
A defect that makes the data unusable is a :class:`~model.errors.DataFileError`
naming the file and line; values in another unit (joints that look like
radians, coordinates that look like m, cm or inches) are a
:class:`~model.errors.UserError` naming the flag that converts them
(:mod:`model.units`); joints outside their limits are a :class:`MeasurementWarning`.
"""

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.errors import DataFileError, UserError
from model.units import radians_message

__all__ = ["Measurements", "MeasurementWarning", "measurements_to_csv", "read_measurements",
           "parse_measurements", "check_measurements", "radians_message", "DEFAULT_STATION"]

#: station id of a file without a ``station`` column.
DEFAULT_STATION = "S1"


class MeasurementWarning(UserWarning):
    """Measurement data that can be used but look suspicious (units, limits)."""


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured reference-point positions, one row per point.

    Attributes
    ----------
    config_ids : tuple of str, length n_configs
        Id of each measurement (a visit of one configuration).
    q : array, shape (n_configs, n_joints), [deg or mm]
        Joint values as the controller reports them.
    station_ids : tuple of str, length n_stations
        Tracker placements, in order of first appearance (``("S1",)`` when the file has none).
    config : array of int, shape (n_rows,)
        Index into ``config_ids`` of each row.
    point : array of int, shape (n_rows,)
        1-based tool reference point of each row.
    station : array of int, shape (n_rows,)
        Index into ``station_ids`` of each row.
    xyz : array, shape (n_rows, 3), [mm]
        Measured position in that station's tracker frame.
    source : str
        File name (or ``<memory>``), for messages.
    has_station_column : bool
        Whether the CSV had a ``station`` column.
    pose_ids : tuple of str or None, length n_configs
        The optional ``pose`` column: configs sharing a value are repeats of one
        pose (:mod:`identify.cross_validation` keeps them in one fold).
    """

    config_ids: tuple
    q: np.ndarray
    station_ids: tuple
    config: np.ndarray
    point: np.ndarray
    station: np.ndarray
    xyz: np.ndarray
    source: str = "<memory>"
    has_station_column: bool = False
    pose_ids: tuple | None = None

    @property
    def n_configs(self):
        return len(self.config_ids)

    @property
    def n_rows(self):
        return self.xyz.shape[0]

    def select(self, rows):
        """The measurements of some rows (bool mask or indices); configs and stations keep their ids and order."""
        rows = np.asarray(rows)
        rows = np.flatnonzero(rows) if rows.dtype == bool else rows.astype(int)
        return Measurements(self.config_ids, self.q, self.station_ids, self.config[rows], self.point[rows],
                            self.station[rows], self.xyz[rows], self.source, self.has_station_column,
                            self.pose_ids)


def measurements_to_csv(measurements, comment=None):
    """SPEC CSV text of ``measurements`` (station column when there are several stations)."""
    m = measurements
    n_joints = m.q.shape[1]
    with_station = m.has_station_column or len(m.station_ids) > 1
    header = ["config"] + [f"q{k}" for k in range(1, n_joints + 1)] + ["point", "x", "y", "z"]
    if with_station:
        header.append("station")
    if m.pose_ids is not None:
        header.append("pose")
    lines = []
    if comment:
        lines += [f"# {line}" for line in comment.splitlines()]
    lines.append(",".join(header))
    for r in range(m.n_rows):
        c = m.config[r]
        cells = [m.config_ids[c]] + [repr(float(v)) for v in m.q[c]] + [str(int(m.point[r]))]
        cells += [f"{v:.6f}" for v in m.xyz[r]]
        if with_station:
            cells.append(m.station_ids[m.station[r]])
        if m.pose_ids is not None:
            cells.append(m.pose_ids[c])
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def read_measurements(path, robot, *, joint_tolerance=1e-9, units=None, check_length_unit=True):
    """Read and validate SPEC's measurement CSV for ``robot``.

    Parameters
    ----------
    path : str or Path
    robot : Robot
        Gives the joint columns ``q1..qN``, the number of tool points and the limits.
    joint_tolerance : float, [deg or mm]
        Largest difference between the joint values of two rows of one config.
    units : model.units.InputUnits, optional
        Units of the file (``--length-unit``, ``--angle-unit``); default mm and
        deg with the radians check on.
    check_length_unit : bool
        Refuse coordinates that look like m, cm or inches (off: the caller
        accepts implausible data, :mod:`identify.plausibility` then marks them).

    Returns
    -------
    Measurements

    Raises
    ------
    DataFileError
        Missing file, bad header, NaN or non-numeric cell, unknown point index,
        one config with differing joint values, a point measured twice in one
        config from one station; the message names the file and line.
    UserError
        Joints that look like radians (naming ``--angle-unit rad``),
        coordinates that look like m, cm or inches (naming ``--length-unit``).

    Warns
    -----
    MeasurementWarning
        Joints outside their limits.
    """
    from model.csv_rows import read_data_text

    path = Path(path)
    text = read_data_text(path, "measurement file")
    return parse_measurements(text, robot, source=str(path), joint_tolerance=joint_tolerance, units=units,
                              check_length_unit=check_length_unit)


def _cells(line, source="<memory>", number=None):
    from model.csv_rows import csv_cells

    return csv_cells(line, source, number)


def _finite(source, line, column, cell, what):
    try:
        v = float(cell)
    except ValueError:
        raise DataFileError(source, f"{column} {cell!r} is not a number ({what})", line) from None
    if not math.isfinite(v):
        raise DataFileError(source, f"{column} is {cell!r}: every value must be a finite number ({what})",
                            line)
    return v


def parse_measurements(text, robot, *, source="<memory>", joint_tolerance=1e-9, units=None,
                       check_length_unit=True):
    """Parse and validate measurement CSV ``text`` (see :func:`read_measurements`)."""
    n_joints = robot.n_joints
    joint_columns = [f"q{k}" for k in range(1, n_joints + 1)]
    required = ["config"] + joint_columns + ["point", "x", "y", "z"]
    expected_text = ",".join(required) + "[,station][,pose]"
    lines = [(i, line) for i, line in enumerate(text.splitlines(), 1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise DataFileError(source, f"no header and no data; expected header {expected_text}")
    header_line, header_text = lines[0]
    header = _cells(header_text, source, header_line)
    seen = set()
    for name in header:
        if name in seen:
            raise DataFileError(source, f"column {name!r} appears twice in the header", header_line)
        seen.add(name)
    missing = [c for c in required if c not in seen]
    if missing:
        raise DataFileError(source, f"missing column(s) {', '.join(missing)}; expected header "
                                    f"{expected_text} for robot {robot.name} ({n_joints} joints)", header_line)
    extra = [c for c in header if c not in required and c not in ("station", "pose")]
    if extra:
        named = ", ".join(c[:40] for c in extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        raise DataFileError(source, f"unexpected column(s) {named}; expected header "
                                    f"{expected_text} for robot {robot.name} ({n_joints} joints)", header_line)
    col = {name: k for k, name in enumerate(header)}
    has_station = "station" in col
    has_pose = "pose" in col
    config_pose = []
    n_cells = len(header)
    n_points = robot.n_points

    config_ids, config_index, config_q, config_line = [], {}, [], []
    station_ids, station_index = [], {}
    rows_config, rows_point, rows_station, rows_xyz, rows_line = [], [], [], [], []
    first_seen = {}
    for line, raw in lines[1:]:
        cells = _cells(raw, source, line)
        if len(cells) != n_cells:
            raise DataFileError(source, f"expected {n_cells} cells ({','.join(header)}), got {len(cells)}", line)
        cid = cells[col["config"]]
        if not cid:
            raise DataFileError(source, "empty config id", line)
        q = [_finite(source, line, c, cells[col[c]], "joint values in deg") for c in joint_columns]
        point_cell = cells[col["point"]]
        try:
            point = int(point_cell)
        except ValueError:
            try:
                value = float(point_cell)
            except ValueError:
                value = math.nan
            if not (math.isfinite(value) and value == int(value)):
                raise DataFileError(source, f"point {point_cell!r} is not a point index "
                                            f"(1..{n_points})", line) from None
            point = int(value)
        if not 1 <= point <= n_points:
            raise DataFileError(source, f"unknown point index {point}: robot {robot.name} has "
                                        f"{n_points} tool point(s), indices 1..{n_points}", line)
        xyz = [_finite(source, line, c, cells[col[c]], "coordinates in mm") for c in ("x", "y", "z")]
        sid = cells[col["station"]] if has_station else DEFAULT_STATION
        if not sid:
            raise DataFileError(source, "empty station id", line)

        pose = cells[col["pose"]] if has_pose else None
        if has_pose and not pose:
            raise DataFileError(source, "empty pose id", line)
        if cid not in config_index:
            config_index[cid] = len(config_ids)
            config_ids.append(cid)
            config_q.append(q)
            config_line.append(line)
            config_pose.append(pose)
        else:
            if pose != config_pose[config_index[cid]]:
                raise DataFileError(source, f"config {cid!r} has pose {pose!r} here but "
                                            f"{config_pose[config_index[cid]]!r} on line "
                                            f"{config_line[config_index[cid]]}: one config is one pose", line)
            c = config_index[cid]
            q0 = config_q[c]
            for name, a, b in zip(joint_columns, q0, q):
                if abs(a - b) > joint_tolerance * max(1.0, abs(a)):
                    raise DataFileError(
                        source, f"config {cid!r} has {name} = {b!r} here but {a!r} on line "
                                f"{config_line[c]}: all rows of one config carry the same joint values "
                                "(a repeated measurement of a pose is a separate config)", line)
        if sid not in station_index:
            station_index[sid] = len(station_ids)
            station_ids.append(sid)
        key = (cid, sid, point)
        if key in first_seen:
            raise DataFileError(source, f"point {point} of config {cid!r} (station {sid}) is measured twice "
                                        f"(also on line {first_seen[key]}); a repeated measurement is "
                                        "a separate config", line)
        first_seen[key] = line
        rows_config.append(config_index[cid])
        rows_point.append(point)
        rows_station.append(station_index[sid])
        rows_xyz.append(xyz)
        rows_line.append(line)
    if not rows_xyz:
        raise DataFileError(source, "the file has a header but no measurement rows")
    from model.units import InputUnits

    units = InputUnits() if units is None else units
    measurements = Measurements(
        config_ids=tuple(config_ids),
        q=units.joints_to_spec(np.array(config_q, dtype=float).reshape(-1, n_joints), robot),
        station_ids=tuple(station_ids),
        config=np.array(rows_config, dtype=int),
        point=np.array(rows_point, dtype=int),
        station=np.array(rows_station, dtype=int),
        xyz=units.lengths_to_spec(np.array(rows_xyz, dtype=float).reshape(-1, 3)),
        source=source,
        has_station_column=has_station,
        pose_ids=tuple(config_pose) if has_pose else None,
    )
    units.check_radians(measurements.q, robot, source)
    from model.ranges import check_coordinates, check_joint_values

    check_joint_values(measurements.q, robot, source, config_line)
    check_coordinates(measurements.xyz, source, rows_line)
    if check_length_unit:
        _check_length_unit(measurements, robot)
    _warn_suspicious(measurements, robot, config_line)
    return measurements


def _check_length_unit(m, robot):
    """A :class:`UserError` naming ``--length-unit`` when the coordinates look like m, cm or inches."""
    from .plausibility import data_length_scale, scale_problem

    problem = scale_problem(data_length_scale(m, robot))
    if problem and "--length-unit" in problem:
        raise UserError(f"{m.source}: {problem}")


def check_measurements(measurements, robot):
    """Check that in-memory ``measurements`` fit ``robot`` (shapes, indices, finite values).

    Raises
    ------
    UserError
        Naming ``measurements.source`` and what is wrong.
    """
    m = measurements
    src = m.source
    if m.q.ndim != 2 or m.q.shape[1] != robot.n_joints:
        raise UserError(f"{src}: joint values have shape {m.q.shape}, robot {robot.name} has "
                        f"{robot.n_joints} joints")
    if len(m.config_ids) != m.q.shape[0]:
        raise UserError(f"{src}: {len(m.config_ids)} config ids for {m.q.shape[0]} joint rows")
    n = m.xyz.shape[0]
    if m.xyz.shape != (n, 3) or m.config.shape != (n,) or m.point.shape != (n,) or m.station.shape != (n,):
        raise UserError(f"{src}: rows of inconsistent shapes (xyz {m.xyz.shape}, config {m.config.shape}, "
                        f"point {m.point.shape}, station {m.station.shape})")
    if n == 0:
        raise UserError(f"{src}: no measurement rows")
    if not (np.all(np.isfinite(m.xyz)) and np.all(np.isfinite(m.q))):
        raise UserError(f"{src}: measurements contain NaN or infinite values")
    if m.point.min() < 1 or m.point.max() > robot.n_points:
        raise UserError(f"{src}: point indices must lie in 1..{robot.n_points} for robot {robot.name}")
    if m.config.min() < 0 or m.config.max() >= m.n_configs:
        raise UserError(f"{src}: config index out of range")
    if m.station.min() < 0 or m.station.max() >= len(m.station_ids):
        raise UserError(f"{src}: station index out of range")


def _warn_suspicious(m, robot, config_line):
    """A warning for joints outside their limits (the robot may really have been there)."""
    src = m.source
    lim = robot.joint_limits
    outside = (m.q < lim[:, 0] - 1e-9) | (m.q > lim[:, 1] + 1e-9)
    if np.any(outside):
        bad = np.flatnonzero(outside.any(axis=1))
        c = int(bad[0])
        k = int(np.flatnonzero(outside[c])[0])
        more = f" ({bad.size} configs in all)" if bad.size > 1 else ""
        warnings.warn(f"{src}:{config_line[c]}: config {m.config_ids[c]!r} has q{k + 1} = {m.q[c, k]:g} "
                      f"outside its limits [{lim[k, 0]:g}, {lim[k, 1]:g}]{more}", MeasurementWarning,
                      stacklevel=3)

