"""``python -m identify compensate TARGETS.csv --result result.json [-o out.csv] [--position-only]``.

TARGETS.csv has a header with the columns ``q1..qN`` (deg, the robot's joint
count; ``#`` lines are comments); other columns (an id, ``repeats``...) are
copied through. The output has the same columns with ``q1..qN`` corrected,
followed by ``error``: the predicted RMS TCP error left [mm].
"""

import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from model.cli_support import check_outputs, write_text_atomic
from model.errors import DataFileError

__all__ = ["run", "read_targets", "read_result"]


def read_result(path):
    """The :class:`~identify.compensate.CalibratedModel` of a result.json (or truth.json)."""
    from .compensate import model_from_result

    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "no such result file; run python -m identify first")
    try:
        document = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataFileError(path, f"not a readable JSON result ({e})") from None
    model = model_from_result(document, str(path))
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


def read_targets(path, robot):
    """Header, rows (list of cells), their 1-based lines, and q (K, n_joints) [deg or mm]."""
    from model.joint_table import read_joint_table

    table = read_joint_table(path, robot, "targets", "target rows")
    return table.header, table.rows, table.lines, table.q


def run(args):
    from .compensate import TargetError, compensate, predicted_tcp_error
    from .measurements import radians_message

    check_outputs([("-o", args.output)], [("targets file", args.targets), ("result file", args.result)])
    model = read_result(args.result)
    if getattr(args, "payload", None) is not None:
        model = with_payload(model, args.payload)
    robot = model.nominal
    header, body, lines, q = read_targets(args.targets, robot)
    radians = radians_message(q, robot, str(args.targets))
    if radians:
        print(f"python -m identify compensate: warning: {radians}", file=sys.stderr)
    try:
        result = compensate(model, q, position_only=args.position_only)
    except TargetError as e:
        raise DataFileError(args.targets, e.message, lines[e.row]) from None
    error = predicted_tcp_error(model, result.q)
    cols = {f"q{k}": k - 1 for k in range(1, robot.n_joints + 1)}
    out_header = [h for h in header if h != "error"] + ["error"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(out_header)
    for r, qk, ek in zip(body, result.q, error):
        cells = []
        for h, c in zip(header, r):
            if h == "error":
                continue
            cells.append(f"{qk[cols[h]]:.9f}" if h in cols else c)
        writer.writerow(cells + [f"{ek:.6f}"])
    if args.output:
        write_text_atomic(args.output, buf.getvalue())
        print(f"{args.output}: {len(body)} corrected target(s); predicted TCP error "
              f"{np.min(error):.4f} to {np.max(error):.4f} mm", file=sys.stderr)
    else:
        sys.stdout.write(buf.getvalue())
    return 0
