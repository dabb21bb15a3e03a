"""``python -m doe design | evaluate | simulate`` (SPEC, Commands).

Each subcommand is one plain function in its own module; this file only parses.
"""

import argparse
import sys

from model.cli_support import OneLineArgumentParser

__all__ = ["get_argument_parser", "main"]


def _seed(text):
    """argparse type: a non-negative integer seed."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; give a seed >= 0")
    return value


def _common(p, test_pose=True):
    p.add_argument("--robot", default="kr270", help="built-in name or robot TOML file (default kr270)")
    if test_pose:
        p.add_argument("--test-pose", action="append", default=None, metavar="Q",
                       help="test pose, comma-separated joints in deg (write --test-pose=-45,20); repeatable")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    from model.units import add_unit_arguments

    add_unit_arguments(p, "plans, candidates files and --test-pose" if test_pose else "the plan")


def get_argument_parser():
    parser = OneLineArgumentParser(prog="python -m doe", description="Design of calibration experiments.")
    sub = parser.add_subparsers(dest="command", required=True)

    d = sub.add_parser("design", help="choose the measurement poses (test-pose criterion rho0)")
    _common(d)
    d.add_argument("--measurements", type=int, default=18, metavar="N", help="number of measurements N (default 18)")
    d.add_argument("--poses", type=int, default=None, metavar="M", help="number of distinct poses M (default free)")
    d.add_argument("--sigma", type=float, default=0.01, metavar="MM", help="measurement noise std in mm (default 0.01)")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--candidates", type=int, default=10000, metavar="K", help="quasi-random candidate poses (default 10000)")
    g.add_argument("--candidates-file", default=None, metavar="CSV", help="candidate poses: CSV with q1..qN columns")
    d.add_argument("--known", default=None, metavar="G", help="none, base, tool or base,tool (default: robot file)")
    d.add_argument("--fix", default="", metavar="NAMES", help="comma-separated parameters held at nominal")
    d.add_argument("--criterion", default="test-pose", choices=["test-pose", "D", "A", "E"],
                   help="design criterion (default test-pose)")
    d.add_argument("--tradeoff", action="store_true", help="print rho0 against the number of distinct poses M")
    d.add_argument("--target-rho0", type=float, default=None, metavar="MM",
                   help="report the smallest N whose plan reaches this rho0 [mm]")
    d.add_argument("--joint-margin", type=float, default=2.0, metavar="D",
                   help="keep every pose this far inside the joint limits, deg (mm for prismatic joints); default 2")
    d.add_argument("--workcell-margin", type=float, default=0.0, metavar="MM",
                   help="keep the reference points this far inside the work-cell box [mm]; default 0")
    d.add_argument("--tracker", action="append", default=None, metavar="X,Y,Z",
                   help="tracker placement in the robot base frame [mm]; repeat for several placements")
    d.add_argument("-o", "--output", default="plan.csv", metavar="plan.csv", help="plan file to write (default plan.csv)")
    d.add_argument("--report", default="design.json", metavar="design.json", help="report to write (default design.json)")
    d.add_argument("--html", default=None, metavar="FILE", help="also write a self-contained HTML report")

    e = sub.add_parser("evaluate", help="predicted and Monte-Carlo rho0 of a plan")
    e.add_argument("plan", metavar="PLAN.csv")
    _common(e)
    e.add_argument("--sigma", type=float, default=0.01, metavar="MM", help="measurement noise std in mm (default 0.01)")
    e.add_argument("--known", default=None, metavar="G", help="none, base, tool or base,tool (default: robot file)")
    e.add_argument("--fix", default="", metavar="NAMES", help="comma-separated parameters held at nominal")
    e.add_argument("--trials", type=int, default=0, metavar="T", help="Monte-Carlo trials (default 0: prediction only)")
    e.add_argument("--report", default=None, metavar="evaluate.json", help="report to write")
    e.add_argument("--html", default=None, metavar="FILE", help="also write a self-contained HTML report")

    s = sub.add_parser("simulate", help="synthetic measurements of a plan from a perturbed robot")
    s.add_argument("plan", metavar="PLAN.csv")
    s.add_argument("-o", "--output", required=True, metavar="MEAS.csv", help="measurement CSV to write")
    _common(s, test_pose=False)
    n = s.add_mutually_exclusive_group()
    n.add_argument("--sigma", type=float, default=None, metavar="MM", help="isotropic noise std in mm (default 0.01)")
    n.add_argument("--tracker-noise", default=None, metavar="A,B,C",
                   help="radial std A mm, transverse std B mm + C um per m of distance")
    s.add_argument("--deviation-std", default=None, metavar="MM,DEG[,NG]", help="std of the simulated deviations")
    s.add_argument("--nongeometric-std", default=None, metavar="DEG",
                   help="spread of the drawn non-geometric terms: harmonic amplitude and largest gravity "
                        "deflection std (deg, default 0.01)")
    s.add_argument("--stations", type=int, default=None, metavar="N",
                   help="number of tracker stations (default 1; a plan with a station column fixes them)")
    s.add_argument("--missing", type=float, default=0.0, metavar="FRACTION", help="fraction of points not visible")
    s.add_argument("--truth", default=None, metavar="truth.json", help="write the true values here")
    return parser


def main(argv=None):
    from model.cli_support import run_command

    argv = sys.argv[1:] if argv is None else list(argv)
    args = get_argument_parser().parse_args(argv)
    args.argv = argv                        # the command line, for the reports' provenance
    if args.command == "design":
        from .design_command import run
    elif args.command == "evaluate":
        from .evaluate_command import run
    else:
        from .simulate_command import run
    return run_command(run, args, f"python -m doe {args.command}")


if __name__ == "__main__":
    sys.exit(main())
