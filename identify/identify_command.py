"""``python -m identify MEAS.csv ...``: identification, ``result.json`` and the stdout tables (SPEC)."""

import json
import sys
import warnings
from pathlib import Path

from model.cli_support import parse_names, write_text_atomic
from model.errors import UserError
from model.robot_file import load_robot
from model.unknowns import parse_known

PROG = "python -m identify"

__all__ = ["identify_options", "run"]


def _warn(message):
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def _read(path, robot):
    from .measurements import MeasurementWarning, read_measurements

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeasurementWarning)
        measurements = read_measurements(path, robot)
    for w in caught:
        if issubclass(w.category, MeasurementWarning):
            _warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return measurements


def _check_output_directory(path, what):
    directory = Path(path).parent
    if str(directory) and not directory.is_dir():
        raise UserError(f"{what} {path}: directory {directory} does not exist")
    if what == "-o" and Path(path).is_dir():
        raise UserError(f"{what} {path}: is a directory; give the name of the report file to write")


def identify_options(args, robot):
    """The :class:`~identify.options.IdentifyOptions` of the command's flags (user errors: exit 2)."""
    from .bounds import read_bounds
    from .least_squares import check_qp_solver
    from .noise import parse_tracker_noise
    from .options import IdentifyOptions

    fix = parse_names(args.fix)
    for name in fix:
        robot.parameter_index(name)  # UnknownParameterError names the parameter
    if args.sampling < 0:
        raise UserError(f"--sampling {args.sampling}: expected a number of samples >= 0")
    if args.qp_solver != "clarabel":
        check_qp_solver(args.qp_solver)
    return IdentifyOptions(
        known=parse_known(args.known) if args.known is not None else None,
        fix=fix,
        bounds=read_bounds(args.bounds, robot) if args.bounds else None,
        method=args.method,
        qp_solver=args.qp_solver,
        tracker_noise=parse_tracker_noise(args.tracker_noise) if args.tracker_noise else None,
        sampling=args.sampling,
    )


def run(args):
    """Run the identification command; user errors raise :class:`UserError` (exit 2)."""
    from .identification import identify

    robot = load_robot(args.robot)
    options = identify_options(args, robot)
    if args.plots:
        from .plots import require_matplotlib

        require_matplotlib()
        plots = Path(args.plots)
        if plots.exists() and not plots.is_dir():
            raise UserError(f"--plots {plots}: exists and is not a directory")
        _check_output_directory(plots.resolve(), "--plots")
    _check_output_directory(args.output, "-o")

    measurements = _read(args.measurements, robot)
    held_out = _read(args.validate, robot) if args.validate else None

    result = identify(robot, measurements, options)
    validation = None
    if held_out is not None:
        from .validation import validation_residuals

        validation = validation_residuals(result, held_out)

    from .report import format_tables, result_document

    document = result_document(result, robot, validation=validation, source=str(args.measurements))
    text = json.dumps(document, indent=2, allow_nan=False) + "\n"
    pngs = None
    if args.plots:
        from .plots import render_plots

        pngs = render_plots(result, measurements)
    if pngs is not None:
        from .plots import write_plots

        write_plots(args.plots, pngs)
    write_text_atomic(args.output, text)

    sys.stdout.write(format_tables(result, robot, validation=validation))
    print(f"wrote {args.output}" + (f" and plots in {args.plots}" if pngs is not None else ""))
    for message in result.warnings:
        _warn(message)
    if validation is not None:
        from .validation import validation_warning

        message = validation_warning(result, validation)
        if message:
            _warn(message)
    return 0
