"""``python -m identify compare MEAS.csv --robot R [--models LIST] [--cv K] [-o compare.json]
[--write-robot FILE]``: which model do the data support (SPEC, Beyond geometry)."""

import json
import sys

from model.cli_support import check_outputs, parse_names, robot_input, write_files_atomic
from model.errors import UserError
from model.robot_file import dump_robot_toml, load_robot
from model.unknowns import parse_known

PROG = "python -m identify compare"

__all__ = ["run", "format_table"]


def format_table(comparison):
    """The terminal table: one line per model, the choice marked, skipped models with the reason."""
    lines = [f"{'model':<22} {'unknowns':>8} {'fit RMS mm':>11} {'CV RMS mm':>10} {'CV SE mm':>9} "
             f"{'CV max mm':>10}"]
    for s in comparison.models:
        if s.skipped:
            lines.append(f"{s.name:<22} skipped: {s.skipped}")
            continue
        lines.append(f"{s.name:<22} {s.unknowns:>8d} {s.fit_rms:>11.4f} {s.cv_rms:>10.4f} {s.cv_se:>9.4f} "
                     f"{s.cv_max:>10.4f}" + ("   <- chosen" if s.best else ""))
    lines.append(f"{comparison.cv_folds}-fold cross-validation by pose; chosen by the one-standard-error rule "
                 "(the simplest model whose CV RMS is within one standard error of the lowest)")
    return "\n".join(lines)


def run(args):
    from .compare import DEFAULT_MODELS, compare_models, parse_models
    from .identify_command import _read
    from .noise import parse_tracker_noise
    from .options import IdentifyOptions

    check_outputs([("-o", args.output), ("--write-robot", args.write_robot)],
                  [("measurements", args.measurements), robot_input(args.robot)])
    robot = load_robot(args.robot)
    if args.cv < 2:
        raise UserError(f"--cv {args.cv}: expected at least 2 folds")
    specs = parse_models(args.models or ",".join(DEFAULT_MODELS), robot)
    fix = parse_names(args.fix)
    every = set(robot.parameter_names)
    for s in specs:
        if s.robot is not None:
            every |= set(s.robot.parameter_names)
    for name in fix:
        if name not in every:
            robot.parameter_index(name)   # UnknownParameterError names the parameter
    options = IdentifyOptions(known=parse_known(args.known) if args.known is not None else None, fix=fix,
                              tracker_noise=parse_tracker_noise(args.tracker_noise) if args.tracker_noise else None)
    from model.units import units_from_args

    measurements = _read(args.measurements, robot, units_from_args(args))
    exclusions = ()
    if args.exclude:   # compare fits without outlier search: the user leaves identify's gross errors out
        from .outliers import parse_exclusions, user_excluded_rows

        exclusions = parse_exclusions(args.exclude)
        measurements = measurements.select(~user_excluded_rows(measurements, exclusions))
    from model.progress import Progress

    with Progress(args.cv, "identify compare", unit="folds") as progress:
        comparison = compare_models(specs, measurements, folds=args.cv, options=options, seed=args.seed,
                                    progress=progress)
    print(format_table(comparison))
    best = comparison.best_score()
    if best is None:
        raise UserError(f"{args.measurements}: no model could be fitted and cross-validated; see the reasons above")
    files = []
    if args.output:
        doc = comparison.as_dict()
        if exclusions:
            doc["exclude"] = [c if p is None else f"{c}:{p}" for c, p in exclusions]
        files.append((args.output, json.dumps(doc, indent=2) + "\n"))
    if args.write_robot:
        files.append((args.write_robot, dump_robot_toml(best.robot.replace(name=f"{robot.name}_{best.name}"
                                                                                .replace("+", "_")))))
    write_files_atomic(files)
    for path, _ in files:
        print(f"{path}: written", file=sys.stderr)
    return 0
