"""Plans of experiments: SPEC's plan CSV ``pose,q1,...,qN,repeats``.

A plan designed with tracker placements (``doe design --tracker``) adds
``station,tracker_x,tracker_y,tracker_z,points``: the station of each pose (S1,
S2, ... in ``--tracker`` order), that tracker's position [mm, robot base frame]
and the indices of the points it sees, joined by ``;`` (SPEC, Design feasibility).
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.errors import DataFileError, UserError

__all__ = ["Plan", "read_plan", "plan_to_csv", "check_plan"]


@dataclass(frozen=True, eq=False)
class Plan:
    """Distinct poses and how often each is measured.

    q : array, shape (m, n_joints), [deg or mm];  repeats : array of int, shape (m,), >= 1.
    """

    q: np.ndarray
    repeats: np.ndarray
    pose_ids: tuple = ()
    #: station id of each pose (empty: one station, every point measured)
    stations: tuple = ()
    #: tracker position [mm, base frame] of each station id
    trackers: dict = None
    #: bool array (m, n_points): the points measured at each pose (None: every point)
    points: np.ndarray | None = None

    @property
    def has_stations(self):
        """Whether the plan fixes stations and visible points (the tracker columns)."""
        return bool(self.stations)

    @property
    def station_ids(self):
        """Station ids in order of first use by number (``S1, S2, ...``); ``("S1",)`` without stations."""
        if not self.stations:
            return ("S1",)
        return tuple(sorted(set(self.stations), key=_station_key))

    def station_index(self):
        """int array (m,): index of each pose's station in :attr:`station_ids`."""
        if not self.stations:
            return np.zeros(self.poses, dtype=int)
        ids = self.station_ids
        return np.array([ids.index(s) for s in self.stations], dtype=int)

    def visible(self, n_points):
        """bool array (m, n_points): the points measured at each pose."""
        if self.points is None:
            return np.ones((self.poses, n_points), dtype=bool)
        return np.asarray(self.points, dtype=bool)

    @property
    def measurements(self):
        """N, the number of measurements."""
        return int(np.sum(self.repeats))

    @property
    def poses(self):
        """m, the number of distinct poses."""
        return int(self.q.shape[0])

    def expanded(self):
        """Joint values of every measurement, repeats included: shape (N, n_joints)."""
        return np.repeat(self.q, self.repeats, axis=0)


def _station_key(sid):
    return (0, int(sid[1:])) if sid[:1] == "S" and sid[1:].isdigit() else (1, sid)


TRACKER_COLUMNS = ["station", "tracker_x", "tracker_y", "tracker_z", "points"]


def read_plan(path, robot, units=None):
    """Read and validate a plan CSV for ``robot`` (joint count; limits are the caller's business).

    ``units`` (:class:`model.units.InputUnits`) converts the joint values to deg / mm and checks
    them for radians (default: deg, check on)."""
    from model.csv_rows import csv_rows, read_data_text

    path = Path(path)
    text = read_data_text(path, "plan file")
    n = robot.n_joints
    expected = ["pose"] + [f"q{k}" for k in range(1, n + 1)] + ["repeats"]

    rows = csv_rows(text, path)
    if not rows:
        raise DataFileError(path, f"empty plan; expected header {','.join(expected)}")
    line, header = rows[0]
    header = [h.strip() for h in header]
    with_stations = header == expected + TRACKER_COLUMNS
    if header != expected and not with_stations:
        raise DataFileError(path, f"header {','.join(header)!r}: expected {','.join(expected)} "
                                  f"[,{','.join(TRACKER_COLUMNS)}] for robot {robot.name}", line)
    if with_stations:
        expected = expected + TRACKER_COLUMNS
    q, repeats, ids, stations, trackers, points = [], [], [], [], {}, []
    for line, r in rows[1:]:
        if len(r) != len(expected):
            raise DataFileError(path, f"expected {len(expected)} cells, got {len(r)}", line)
        try:
            values = [float(v) for v in r[1:n + 1]]
        except ValueError:
            raise DataFileError(path, "joint values must be numbers in deg", line) from None
        if not all(math.isfinite(v) for v in values):
            raise DataFileError(path, "joint values must be finite", line)
        try:
            k = int(r[n + 1])
        except ValueError:
            raise DataFileError(path, f"repeats {r[n + 1]!r} must be an integer >= 1", line) from None
        if k < 1:
            raise DataFileError(path, f"repeats {k} must be >= 1", line)
        ids.append(r[0].strip())
        q.append(values)
        repeats.append(k)
        if with_stations:
            sid, c, seen = _station_cells(path, line, r[n + 2:], robot.n_points)
            if sid in trackers and not np.allclose(trackers[sid], c, rtol=0, atol=1e-6):
                raise DataFileError(path, f"station {sid} has tracker position {','.join(f'{v:g}' for v in c)} "
                                          f"here and {','.join(f'{v:g}' for v in trackers[sid])} on an earlier "
                                          "line; one station is one tracker placement", line)
            trackers.setdefault(sid, c)
            stations.append(sid)
            points.append(seen)
    if not q:
        raise DataFileError(path, "plan has no pose")
    from model.units import InputUnits

    units = InputUnits() if units is None else units
    q = units.joints_to_spec(np.array(q), robot)
    units.check_radians(q, robot, str(path))
    from model.ranges import check_joint_values

    check_joint_values(q, robot, path)
    if with_stations:
        trackers = {sid: units.lengths_to_spec(c) for sid, c in trackers.items()}
        return Plan(q, np.array(repeats, dtype=int), tuple(ids), tuple(stations), trackers,
                    np.array(points, dtype=bool))
    return Plan(q, np.array(repeats, dtype=int), tuple(ids))


def _station_cells(path, line, cells, n_points):
    """station, tracker position [mm] and visible-point mask of one plan row."""
    sid = cells[0].strip()
    if not sid:
        raise DataFileError(path, "empty station id", line)
    try:
        c = np.array([float(v) for v in cells[1:4]])
    except ValueError:
        raise DataFileError(path, "tracker_x,tracker_y,tracker_z must be numbers in mm", line) from None
    if not np.all(np.isfinite(c)):
        raise DataFileError(path, "tracker_x,tracker_y,tracker_z must be finite", line)
    seen = np.zeros(n_points, dtype=bool)
    text = cells[4].strip()
    try:
        indices = [int(v) for v in text.split(";")] if text else []
    except ValueError:
        raise DataFileError(path, f"points {text!r}: expected point indices joined by ';' (e.g. 1;3)", line) from None
    if not indices:
        raise DataFileError(path, "points is empty: a pose needs at least one visible point", line)
    for j in indices:
        if not 1 <= j <= n_points:
            raise DataFileError(path, f"points {text!r}: point {j} does not exist (the tool has {n_points})", line)
        if seen[j - 1]:
            raise DataFileError(path, f"points {text!r}: point {j} is listed twice", line)
        seen[j - 1] = True
    return sid, c, seen


def plan_to_csv(plan):
    """SPEC plan CSV text."""
    n = plan.q.shape[1]
    lines = [",".join(["pose"] + [f"q{k}" for k in range(1, n + 1)] + ["repeats"]
                      + (TRACKER_COLUMNS if plan.has_stations else []))]
    ids = plan.pose_ids or tuple(str(i) for i in range(1, plan.poses + 1))
    for i, (pid, qi, k) in enumerate(zip(ids, plan.q, plan.repeats)):
        # round first: -1e-9 would print as -0.000000
        cells = [pid] + [_number(v) for v in qi] + [str(int(k))]
        if plan.has_stations:
            sid = plan.stations[i]
            cells += [sid] + [_number(v) for v in plan.trackers[sid]]
            cells.append(";".join(str(j + 1) for j in np.flatnonzero(plan.points[i])))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def _number(v):
    return f"{round(float(v), 6) + 0.0:.6f}"


def check_plan(plan, robot, path, prog):
    """Checks a command makes on a plan it was given: every pose within the joint limits
    (else a one-line error naming the pose). Radians are checked on reading (:func:`read_plan`)."""
    inside = robot.within_limits(plan.q)
    if not np.all(inside):
        k = int(np.flatnonzero(~inside)[0])
        pid = plan.pose_ids[k] if plan.pose_ids else str(k + 1)
        raise UserError(f"{path}: pose {pid} is outside the joint limits of robot {robot.name}")
