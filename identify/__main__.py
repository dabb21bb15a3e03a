"""``python -m identify MEAS.csv ...``, ``python -m identify compensate TARGETS.csv ...`` and
``python -m identify export result.json ...`` (SPEC)."""

import sys

from model.cli_support import OneLineArgumentParser

__all__ = ["get_argument_parser", "get_compensate_parser", "get_export_parser", "main"]


def add_model_arguments(p):
    """--known, --fix and --tracker-noise: what is fitted and how it is weighted (identify, compare)."""
    p.add_argument("--known", default=None, metavar="G", help="none, base, tool or base,tool (default: robot file)")
    p.add_argument("--fix", default="", metavar="NAMES", help="comma-separated parameters held at nominal")
    p.add_argument("--tracker-noise", default=None, metavar="A,B,C",
                   help="radial std A mm, transverse std B mm + C um per m of distance")


def get_argument_parser():
    p = OneLineArgumentParser(prog="python -m identify",
                                description="Identify robot geometry, stations and tool points from measurements. "
                                            "'python -m identify compensate -h' for compensation, "
                                            "'python -m identify export -h' for the calibrated robot file or URDF.")
    p.add_argument("measurements", metavar="MEAS.csv")
    p.add_argument("--robot", default="kr270", help="built-in name or robot TOML file (default kr270)")
    p.add_argument("-o", "--output", default="result.json", metavar="result.json", help="report to write (default result.json)")
    add_model_arguments(p)
    p.add_argument("--bounds", default=None, metavar="FILE", help="TOML name = [lo, hi] on deviations")
    p.add_argument("--method", default="joint", choices=["joint", "two-step"],
                   help="joint (default): all unknowns together; two-step: the paper's step 1 (stations, tool "
                        "points) then step 2 (robot parameters, variable projection), repeated: the same "
                        "optimum, for comparison with the paper")
    p.add_argument("--qp-solver", default="clarabel", metavar="NAME", help="qpsolvers backend (default clarabel)")
    p.add_argument("--sampling", type=int, default=0, metavar="N", help="sampling-based intervals from N samples")
    p.add_argument("--validate", default=None, metavar="MEAS.csv", help="held-out measurements to check")
    p.add_argument("--plots", default=None, metavar="DIR", help="write residual plots (PNG) here")
    p.add_argument("--html", default=None, metavar="FILE", help="also write a self-contained HTML report")
    from model.units import add_unit_arguments

    add_unit_arguments(p, "MEAS.csv and --validate (coordinates; joint values)")
    p.add_argument("--accept-implausible", action="store_true",
                   help="keep a fit that fails the plausibility checks (units, convergence, deviations beyond "
                        "the robot file's plausible limits): a warning and plausible: false in result.json")
    p.add_argument("--outliers", default="exclude", choices=["exclude", "detect", "off"],
                   help="gross errors: exclude them and refit (default), detect (list, keep) or off")
    p.add_argument("--outlier-alpha", type=float, default=0.01, metavar="A",
                   help="probability that a clean data set has any flag (default 0.01)")
    p.add_argument("--exclude", default="", metavar="CONFIG[:POINT],...",
                   help="leave out these configs (or one point of a config)")
    p.add_argument("--cv", type=int, default=None, metavar="K",
                   help="K-fold cross-validation by pose: held-out distance RMS and max (mm)")
    return p


def get_compensate_parser():
    p = OneLineArgumentParser(prog="python -m identify compensate",
                                description="Corrected robot program (joint or Cartesian targets) from an identification result.")
    p.add_argument("targets", metavar="TARGETS.csv")
    p.add_argument("--result", required=True, metavar="result.json")
    p.add_argument("-o", dest="output", default=None, metavar="out.csv", help="CSV to write (default stdout)")
    p.add_argument("--position-only", action="store_true", help="match the TCP alone, smallest joint change")
    p.add_argument("--payload", default=None, metavar="KG[,X,Y,Z]",
                   help="production payload (kg, centre of mass in F, mm) for the gravity compliance; "
                        "needs link masses in the robot file")
    p.add_argument("--orientation", default=None, choices=["abc", "wpr", "quat", "rotvec"],
                   help="orientation columns of Cartesian targets: abc a,b,c (KUKA), wpr w,p,r (FANUC), "
                        "quat qw,qx,qy,qz (ABB), rotvec rx,ry,rz (deg); default from the header")
    p.add_argument("--output", dest="output_mode", default="joints", choices=["joints", "cartesian"],
                   help="joints (default): joints for the identified robot; cartesian: poses to send to "
                        "the unmodified (nominal) controller")
    p.add_argument("--keep-going", action="store_true",
                   help="write every row, marking those that cannot be corrected in the status column")
    p.add_argument("--tcp", default=None, metavar="X,Y,Z", help="production TCP in F (mm), not moved by the "
                                                                "measured tool points")
    p.add_argument("--tool-frame", default=None, metavar="X,Y,Z,RX,RY,RZ",
                   help="production tool frame in F (mm, rotation vector deg)")
    p.add_argument("--user-frame", default=None, metavar="X,Y,Z,RX,RY,RZ",
                   help="frame of the Cartesian targets in the robot base frame (mm, rotation vector deg)")
    from model.units import add_unit_arguments

    add_unit_arguments(p, "TARGETS.csv (x,y,z; joint columns), written back in the same units")
    return p


def get_export_parser():
    p = OneLineArgumentParser(prog="python -m identify export",
                              description="The calibrated robot as a robot TOML file or as the source URDF "
                                          "with calibrated joint origins.")
    p.add_argument("result", metavar="result.json")
    p.add_argument("--format", required=True, choices=["toml", "urdf"])
    p.add_argument("--urdf", default=None, metavar="SOURCE.urdf",
                   help="the URDF to edit (default: the one recorded at import)")
    p.add_argument("--tracker-to-base", default=None, metavar="FILE",
                   help="also write the identified station transform(s) (TOML)")
    p.add_argument("-o", "--output", required=True, metavar="FILE")
    return p


def get_compare_parser():
    p = OneLineArgumentParser(prog="python -m identify compare",
                              description="Fit and cross-validate candidate models (geometric, gravity "
                                          "compliance, harmonics); choose by the one-standard-error rule.")
    p.add_argument("measurements", metavar="MEAS.csv")
    p.add_argument("--robot", default="kr270", help="built-in name or robot TOML file (default kr270)")
    p.add_argument("--models", default=None, metavar="LIST",
                   help="comma-separated models (default geometric,gravity,harmonic1,gravity+harmonic1)")
    p.add_argument("--cv", type=int, default=6, metavar="K", help="folds of the cross-validation by pose (default 6)")
    p.add_argument("-o", "--output", default="compare.json", metavar="compare.json",
                   help="report to write (default compare.json)")
    p.add_argument("--write-robot", default=None, metavar="FILE", help="write the chosen model's robot file")
    add_model_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the fold assignment (default 0)")
    p.add_argument("--exclude", default="", metavar="CONFIG[:POINT],...",
                   help="configs (or one point of a config) left out of every model, as identify --exclude "
                        "(e.g. the gross errors identify excluded)")
    from model.units import add_unit_arguments

    add_unit_arguments(p, "MEAS.csv (coordinates; joint values)")
    return p


def main(argv=None):
    from model.cli_support import run_command

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "compare":
        args = get_compare_parser().parse_args(argv[1:])
        from .compare_command import run as run_compare
        return run_command(run_compare, args, "python -m identify compare")
    if argv and argv[0] == "compensate":
        args = get_compensate_parser().parse_args(argv[1:])
        from .compensate_command import run
        return run_command(run, args, "python -m identify compensate")
    if argv and argv[0] == "export":
        args = get_export_parser().parse_args(argv[1:])
        from .export_command import run
        return run_command(run, args, "python -m identify export")
    args = get_argument_parser().parse_args(argv)
    args.argv = argv                        # the command line, for the reports' provenance
    from .identify_command import run
    return run_command(run, args, "python -m identify")


if __name__ == "__main__":
    sys.exit(main())
