"""``python -m identify MEAS.csv ...``: identification, ``result.json`` and the stdout tables (SPEC)."""

import json
import sys
import warnings
from pathlib import Path

from model.cli_support import check_outputs, parse_names, robot_input, write_files_atomic
from model.errors import UserError
from model.robot_file import load_robot
from model.unknowns import parse_known

PROG = "python -m identify"

__all__ = ["identify_options", "run"]


def _warn(message):
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def _read(path, robot, units=None, check_length_unit=True):
    from .measurements import MeasurementWarning, read_measurements

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeasurementWarning)
        measurements = read_measurements(path, robot, units=units, check_length_unit=check_length_unit)
    for w in caught:
        if issubclass(w.category, MeasurementWarning):
            _warn(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return measurements


def identify_options(args, robot):
    """The :class:`~identify.options.IdentifyOptions` of the command's flags (user errors: exit 2)."""
    from .bounds import read_bounds
    from .least_squares import check_qp_solver
    from .noise import parse_tracker_noise
    from .options import IdentifyOptions
    from .outliers import parse_exclusions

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
        accept_implausible=args.accept_implausible,
        outliers=args.outliers,
        outlier_alpha=args.outlier_alpha,
        exclude=parse_exclusions(args.exclude),
    )


def _provenance(args):
    from model.provenance import provenance, robot_source

    inputs = [("measurements", args.measurements), robot_source(args.robot)]
    if args.validate:
        inputs.append(("validation measurements", args.validate))
    if args.bounds:
        inputs.append(("bounds", args.bounds))
    return provenance(PROG, getattr(args, "argv", []), inputs)


def _kept(measurements, result, options):
    """The rows the fit kept (gross errors and --exclude rows out): those its residuals describe."""
    search = result.outlier_search
    if search is None:
        return measurements
    dropped = search.user_rows | (search.outlier_rows if options.outliers == "exclude" else False)
    return measurements.select(~dropped)


def _cross_validation(robot, measurements, result, options, k):
    """``--cv K`` on the rows the fit kept (gross errors and --exclude rows out, no new search)."""
    from .cross_validation import cross_validate

    kept = _kept(measurements, result, options)
    from model.progress import Progress

    with Progress(k, "cross-validation", unit="folds") as progress:
        return cross_validate(robot, kept, k, options.replace(outliers="off"), progress=progress)


def run(args):
    """Run the identification command; user errors raise :class:`UserError` (exit 2)."""
    from .identification import identify

    robot = load_robot(args.robot)
    options = identify_options(args, robot)
    if args.cv is not None and args.cv < 2:
        raise UserError(f"--cv {args.cv}: expected a number of folds >= 2 (5 or 10 are usual)")
    if args.plots:
        from .plots import require_matplotlib

        require_matplotlib()
        plots = Path(args.plots)
        if plots.exists() and not plots.is_dir():
            raise UserError(f"--plots {plots}: exists and is not a directory")
        if not plots.resolve().parent.is_dir():
            raise UserError(f"--plots {plots}: directory {plots.parent} does not exist")
    from .plots import PLOT_FILES

    plot_files = ([("--plots", Path(args.plots) / name) for name in PLOT_FILES]
                  if args.plots and Path(args.plots).is_dir() else [])
    check_outputs([("-o", args.output), ("--html", args.html)] + plot_files,
                  [("measurement file", args.measurements), ("--validate file", args.validate),
                   robot_input(args.robot), ("--bounds file", args.bounds)])

    from model.units import units_from_args

    units = units_from_args(args)
    strict = not args.accept_implausible   # accepted: the length scale is marked, not refused
    measurements = _read(args.measurements, robot, units, strict)
    held_out = _read(args.validate, robot, units, strict) if args.validate else None

    result = identify(robot, measurements, options)
    if args.cv:
        result.cross_validation = _cross_validation(robot, measurements, result, options, args.cv)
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

        pngs = render_plots(result, _kept(measurements, result, options))
    # Whole or not at all: a failed write (full disk) leaves no plot, no directory, no report.
    files = [(Path(args.plots) / name, data) for name, data in pngs.items()] if pngs else []
    files.append((args.output, text))
    if args.html:
        from .html_report import identification_html

        files.append((args.html, identification_html(json.loads(text), result, _provenance(args))))
    write_files_atomic(files, directories=[args.plots] if pngs else [])

    sys.stdout.write(format_tables(result, robot, validation=validation))
    print(f"wrote {args.output}" + (f" and {args.html}" if args.html else "")
          + (f" and plots in {args.plots}" if pngs is not None else ""))
    for message in result.warnings:
        _warn(message)
    if validation is not None:
        from .validation import validation_warning

        message = validation_warning(result, validation)
        if message:
            _warn(message)
    return 0
