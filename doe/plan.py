"""Plans of experiments: SPEC's plan CSV ``pose,q1,...,qN,repeats``."""

import csv
import math
import sys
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


def read_plan(path, robot):
    """Read and validate a plan CSV for ``robot`` (joint count; limits are the caller's business)."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "no such plan file")
    n = robot.n_joints
    expected = ["pose"] + [f"q{k}" for k in range(1, n + 1)] + ["repeats"]
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataFileError(path, f"cannot be read ({e})") from e
    rows = [(i, r) for i, r in enumerate(csv.reader(text.splitlines()), 1)
            if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise DataFileError(path, f"empty plan; expected header {','.join(expected)}")
    line, header = rows[0]
    header = [h.strip() for h in header]
    if header != expected:
        raise DataFileError(path, f"header {','.join(header)!r}: expected {','.join(expected)} "
                                  f"for robot {robot.name}", line)
    q, repeats, ids = [], [], []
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
    if not q:
        raise DataFileError(path, "plan has no pose")
    return Plan(np.array(q), np.array(repeats, dtype=int), tuple(ids))


def plan_to_csv(plan):
    """SPEC plan CSV text."""
    n = plan.q.shape[1]
    lines = [",".join(["pose"] + [f"q{k}" for k in range(1, n + 1)] + ["repeats"])]
    ids = plan.pose_ids or tuple(str(i) for i in range(1, plan.poses + 1))
    for pid, qi, k in zip(ids, plan.q, plan.repeats):
        # round first: -1e-9 would print as -0.000000
        lines.append(",".join([pid] + [f"{round(float(v), 6) + 0.0:.6f}" for v in qi] + [str(int(k))]))
    return "\n".join(lines) + "\n"


def check_plan(plan, robot, path, prog):
    """Checks a command makes on a plan it was given: every pose within the joint limits
    (else a one-line error naming the pose), and a stderr warning when the joint values
    look like radians (as identify warns for measurements)."""
    from identify.measurements import radians_message

    message = radians_message(plan.q, robot, str(path))
    if message:
        print(f"{prog}: warning: {message}", file=sys.stderr)
    inside = robot.within_limits(plan.q)
    if not np.all(inside):
        k = int(np.flatnonzero(~inside)[0])
        pid = plan.pose_ids[k] if plan.pose_ids else str(k + 1)
        raise UserError(f"{path}: pose {pid} is outside the joint limits of robot {robot.name}")
