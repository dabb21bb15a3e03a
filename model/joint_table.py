"""CSV tables of joint values with a header naming ``q1..qN`` (candidates, targets).

Other columns are kept as text; ``#`` lines are comments; a UTF-8 BOM (a
spreadsheet export) is accepted. Every defect is a
:class:`~model.errors.DataFileError` naming the file and the line.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DataFileError

__all__ = ["JointTable", "read_joint_table"]


@dataclass(frozen=True, eq=False)
class JointTable:
    """header : list of str; rows : list of list of str (the cells); lines : 1-based line of each
    row; q : array, shape (K, n_joints), [deg or mm]."""

    header: list
    rows: list
    lines: list
    q: np.ndarray


def read_joint_table(path, robot, what, row_name):
    """Read a joint table for ``robot``; ``what`` names the file's role ("candidates"), ``row_name``
    one of its rows ("candidate pose")."""
    path = Path(path)
    from .csv_rows import csv_rows, read_data_text

    text = read_data_text(path, f"{what} file")

    rows = csv_rows(text, path)
    n = robot.n_joints
    names = [f"q{k}" for k in range(1, n + 1)]
    if not rows:
        raise DataFileError(path, f"empty {what} file; expected a header with {','.join(names)}")
    line, header = rows[0]
    repeated = sorted({h for h in header if header.count(h) > 1 and h})
    if repeated:
        raise DataFileError(path, f"column {repeated[0]!r} appears twice in the header; which one holds the "
                                  "values is ambiguous: remove or rename one", line)
    missing = [c for c in names if c not in header]
    if missing:
        raise DataFileError(path, f"header lacks column(s) {','.join(missing)}: robot {robot.name} has "
                                  f"{n} joints, expected columns {','.join(names)}", line)
    extra_q = [h for h in header if h.startswith("q") and h[1:].isdigit() and h not in names]
    if extra_q:
        raise DataFileError(path, f"column(s) {','.join(extra_q)}: robot {robot.name} has only {n} joints",
                            line)
    cols = [header.index(c) for c in names]
    q, body, lines = [], [], []
    for line, r in rows[1:]:
        if len(r) != len(header):
            raise DataFileError(path, f"expected {len(header)} cells, got {len(r)}", line)
        try:
            values = [float(r[c]) for c in cols]
        except ValueError:
            raise DataFileError(path, "joint values must be numbers in deg", line) from None
        if not all(math.isfinite(v) for v in values):
            raise DataFileError(path, "joint values must be finite", line)
        q.append(values)
        body.append(r)
        lines.append(line)
    if not q:
        raise DataFileError(path, f"no {row_name}")
    from .ranges import check_joint_values

    check_joint_values(q, robot, path, lines)
    return JointTable(header, body, lines, np.array(q))
