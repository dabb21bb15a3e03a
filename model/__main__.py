"""``python -m model show [R] [--json]``, ``python -m model reduce STRUCTURE.toml [-o robot.toml]`` and
``python -m model import SOURCE --tool TOOL.toml [...]``."""

import json
import sys

from .cli_support import OneLineArgumentParser

__all__ = ["get_argument_parser", "main"]


def get_argument_parser():
    parser = OneLineArgumentParser(prog="python -m model", description="Robot models for calibration.")
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="parameters, joints, tool points and identifiability of a robot")
    show.add_argument("robot", nargs="?", default="kr270", help="built-in name or robot TOML file (default kr270)")
    show.add_argument("--json", action="store_true", help="print JSON instead of tables")
    reduce = sub.add_parser("reduce", help="turn a joint-structure file into an irreducible robot file")
    reduce.add_argument("structure", help="joint-structure TOML file (robot schema without param keys)")
    reduce.add_argument("-o", "--output", default=None, help="robot TOML to write (default: stdout)")
    imp = sub.add_parser("import", help="a URDF or DH table as a complete and irreducible robot file")
    imp.add_argument("source", metavar="SOURCE", help="URDF file or DH table (CSV)")
    imp.add_argument("--format", choices=["urdf", "dh"], default=None, help="default: from the file name")
    imp.add_argument("--base", default=None, metavar="LINK", help="URDF base link (default: the root link)")
    imp.add_argument("--flange", default=None, metavar="LINK", help="URDF flange link (default: the only leaf)")
    imp.add_argument("--tool", default=None, metavar="TOOL.toml",
                     help="required: tool_points and tcp (mm in the flange frame), optional workcell, test_pose, known")
    imp.add_argument("--dh-convention", choices=["standard", "modified"], default="standard",
                     help="DH convention (default standard)")
    imp.add_argument("-o", "--output", default=None, help="robot TOML to write (default: stdout)")
    return parser


def _show(args):
    from .describe import describe_robot, format_description
    from .robot_file import load_robot

    robot = load_robot(args.robot)
    info = describe_robot(robot)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print(format_description(info))


def _reduce(args):
    from .cli_support import check_outputs, write_robot_file
    from .reduction import reduce_structure_file
    from .robot_file import dump_robot_toml

    check_outputs([("-o", args.output)], [("structure file", args.structure)])
    robot, report = reduce_structure_file(args.structure)
    write_robot_file(dump_robot_toml(robot), report, args.output)


def _import(args):
    from .import_command import run

    return run(args)


def main(argv=None):
    from .cli_support import run_command

    args = get_argument_parser().parse_args(argv)
    handler = {"show": _show, "reduce": _reduce, "import": _import}[args.command]
    return run_command(handler, args, f"python -m model {args.command}")   # as doe design, identify compare


if __name__ == "__main__":
    sys.exit(main())
