"""``python -m identify export result.json --format toml|urdf [--urdf SOURCE.urdf]
[--tracker-to-base FILE] -o FILE`` (SPEC, Robot import and export)."""

from pathlib import Path

import numpy as np

from model.errors import SolverError, UserError

from .report import read_result_document

__all__ = ["run", "read_result_document"]


def _fmt(values):
    return "[" + ", ".join(f"{v:.4f}" for v in values) + "]"


def _absorbed(model, document, tracker_file):
    """Lines saying what the base and the tool absorbed (they are not part of a URDF)."""
    robot = model.nominal
    joints = robot.joint_elements
    lines = []
    first = "" if joints[0].param else " and joint 1's offset (dq1 is no parameter of the model)"
    stations = document.get("stations", [])
    for s in stations:
        lines.append(f"base: not in the URDF; station {s['id']} absorbs the base pose{first}: base_to_tracker "
                     f"translation {_fmt(s['translation'])} mm, rotation {_fmt(s['rotation'])} deg"
                     + (f" (written to {tracker_file})" if tracker_file else " (--tracker-to-base FILE writes it)"))
    n = robot.n_joints
    last = "" if joints[-1].param else f" and joint {n}'s offset (dq{n} is no parameter of the model)"
    moved = np.linalg.norm(model.tool_points - robot.tool_points, axis=1)
    lines.append(f"tool: not in the URDF; the identified tool points absorb the flange-to-tool transform{last}: "
                 f"moved by up to {np.max(moved):.4f} mm, TCP {_fmt(model.tcp)} mm in the flange frame "
                 f"(export --format toml keeps them)")
    return lines


def _nongeometric_terms(robot_document):
    """The non-geometric terms a result's robot has, in words (``robot.nongeometric``)."""
    table = robot_document.get("nongeometric")
    if not isinstance(table, dict):
        return "robot.nongeometric"
    terms = []
    if table.get("gravity"):
        terms.append("gravity compliance of joint(s) " + ", ".join(str(j) for j in table["gravity"]))
    if table.get("harmonics"):
        terms.append("harmonics of joint(s) " + ", ".join(str(h.get("joint", "?")) for h in table["harmonics"]
                                                          if isinstance(h, dict)))
    return "; ".join(terms) or "robot.nongeometric"


def run(args):
    from model.cli_support import check_outputs, write_files_atomic

    from .compensate import model_from_result
    from .export import calibrated_toml, calibrated_urdf, station_toml

    check_outputs([("-o", args.output), ("--tracker-to-base", args.tracker_to_base)],
                  [("result file", args.result), ("source URDF", args.urdf)])
    if args.format == "toml" and args.urdf is not None:
        raise UserError(f"--urdf {args.urdf}: only --format urdf edits a URDF; --format toml writes the robot "
                        "file from result.json alone")
    document = read_result_document(args.result)
    robot_document = document.get("robot") if isinstance(document, dict) else None
    if args.format == "urdf" and isinstance(robot_document, dict) and "nongeometric" in robot_document:
        raise UserError(f"{args.result}: the model has non-geometric terms ({_nongeometric_terms(robot_document)}), "
                        "which have no URDF form; export --format toml keeps them")
    model = model_from_result(document, str(args.result))
    from .plausibility import result_refusal

    refusal = result_refusal(document, model.nominal, model.deviations, model.tool_points)
    if refusal:   # an absurd geometry must not become a robot file or a URDF either
        raise UserError(f"{args.result}: cannot export this result: {refusal}")
    files, report = [], []
    if args.format == "toml":
        files.append((args.output, calibrated_toml(model, str(args.result))))
        report.append(f"wrote {args.output}: robot {model.nominal.name}_calibrated, the identified values as "
                      f"nominal ones (bounds shifted with them), tool points and TCP as identified")
    else:
        urdf = args.urdf
        imported = model.nominal.imported or {}
        if urdf is None:
            if imported.get("format") != "urdf":
                raise UserError(f"{args.result}: the robot was not imported from a URDF "
                                f"({'imported from a ' + imported['format'].upper() + ' table' if imported else 'a hand-written robot file'}); "
                                f"give --urdf SOURCE.urdf")
            urdf = imported["file"]
            if not Path(urdf).is_file():
                raise UserError(f"{args.result}: the URDF recorded at import, {urdf}, does not exist; give "
                                f"--urdf SOURCE.urdf")
        check_outputs([("-o", args.output), ("--tracker-to-base", args.tracker_to_base)],
                      [("source URDF", urdf)])
        try:
            export = calibrated_urdf(model, urdf)
        except SolverError as e:
            raise UserError(f"{urdf}: {e}") from None
        try:
            text = export.text.decode("utf-8")
        except UnicodeDecodeError:
            raise UserError(f"{urdf}: not UTF-8 text") from None
        files.append((args.output, text))
        folded = (", joint offsets " + " ".join(export.offsets_folded) + " folded into them"
                  if export.offsets_folded else "")
        report.append(f"wrote {args.output}: calibrated <origin> of {len(export.changed)} joint(s) "
                      f"({', '.join(export.changed) or 'none'}){folded}; every other byte of {urdf} kept")
        report.append(f"check: read back with yourdfpy, its flange is within {export.flange_error:.2g} mm of the "
                      f"identified robot's at 20 configurations")
        report += _absorbed(model, document, args.tracker_to_base)
    if args.tracker_to_base:
        files.append((args.tracker_to_base, station_toml(document.get("stations", []), str(args.result))))
    write_files_atomic(files)
    print("\n".join(report))
    return 0
