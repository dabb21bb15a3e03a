"""``python -m model import SOURCE [--format urdf|dh] [--base LINK] [--flange LINK] --tool TOOL.toml
[--dh-convention standard|modified] [-o robot.toml]`` (SPEC, Robot import and export).

The source becomes a joint structure (:mod:`model.urdf_import`,
:mod:`model.dh_import`) with the measurement tool of ``TOOL.toml``, and is
reduced to its complete and irreducible parameters by
:func:`model.reduction.reduce_structure`, exactly as ``python -m model reduce``
does. The report says which URDF joint or DH row each parameter belongs to.
"""

import tomllib
from pathlib import Path

from .errors import RobotFileError, UserError

__all__ = ["TOOL_KEYS", "read_tool_file", "import_robot", "parameter_sources", "run"]

#: Keys a tool file may hold, with the robot file's meanings.
TOOL_KEYS = ("tool_points", "tcp", "workcell", "test_pose", "known", "normals", "acceptance_deg",
             "keep_out", "link_radius")


def read_tool_file(path):
    """The robot-file keys of a ``TOOL.toml`` (``tool_points`` required)."""
    path = Path(path)
    if not path.is_file():
        raise RobotFileError(path, "file", "no such tool file; --tool TOOL.toml gives the tool_points (mm in "
                                           "the flange frame) and tcp")
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise RobotFileError(path, "file", f"cannot be read ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise RobotFileError(path, "toml", f"not valid TOML ({e})") from None
    for key in document:
        if key not in TOOL_KEYS:
            raise RobotFileError(path, key, f"unknown key in a tool file; allowed: {', '.join(TOOL_KEYS)}")
    if "tool_points" not in document:
        raise RobotFileError(path, "tool_points", "missing reference points [[x, y, z], ...] in mm in the flange "
                                                  "frame (the irreducible parameters depend on their number)")
    return document


def _source_format(source, requested):
    if requested:
        return requested
    suffix = Path(source).suffix.lower()
    if suffix in (".urdf", ".xml"):
        return "urdf"
    if suffix in (".csv", ".dh"):
        return "dh"
    raise UserError(f"{source}: cannot tell the format from the file name; give --format urdf or --format dh")


def import_robot(source, tool, *, format=None, base=None, flange=None, convention="standard"):
    """Import a URDF or DH table and reduce it.

    Parameters
    ----------
    source, tool : str or Path
        The URDF or DH file, and the tool file.
    format : ``"urdf"``, ``"dh"`` or None (from the file name).
    base, flange : str or None
        URDF link names (SPEC defaults: the root link, the only leaf).
    convention : ``"standard"`` or ``"modified"``
        DH convention.

    Returns
    -------
    model.reduction.Reduction
        ``.robot`` is the imported robot; ``.report()`` the reduction's account.
    """
    from .reduction import reduce_structure
    from .robot_file import robot_from_dict

    source = Path(source)
    format = _source_format(source, format)
    tool_keys = read_tool_file(tool)
    if not source.is_file():
        raise UserError(f"{source}: no such {format.upper()} file")
    if format == "urdf":
        from .urdf_import import read_urdf_chain, urdf_chain_elements

        chain = read_urdf_chain(source, base, flange)
        elements = urdf_chain_elements(chain)
        name = chain.robot_name
        imported = {"format": "urdf", "file": str(source.resolve()), "base": chain.base, "flange": chain.flange}
        what = f"URDF {source.name}, links {chain.base} -> {chain.flange}"
    else:
        from .dh_import import dh_chain_elements, read_dh_table

        if base is not None or flange is not None:
            raise UserError(f"{source}: --base and --flange name URDF links; a DH table runs from frame 0 "
                            f"to frame N")
        elements = dh_chain_elements(read_dh_table(source), convention)
        name = source.stem
        imported = {"format": "dh", "file": str(source.resolve()), "convention": convention}
        what = f"DH table {source.name} ({convention} convention)"
    n_points = len(tool_keys["tool_points"]) if isinstance(tool_keys["tool_points"], list) else 0
    document = {"schema_version": 1, "name": name,
                "description": f"imported from {what} by python -m model import; complete and irreducible "
                               f"parameters for {n_points} tool point(s)",
                **tool_keys, "imported": imported, "chain": elements}
    structure = robot_from_dict(document, source=str(tool))
    reduction = reduce_structure(structure)
    reduction.robot = reduction.robot.replace(description=structure.description, source=str(source))
    return reduction


def parameter_sources(robot):
    """Lines saying which URDF joint's ``<origin>`` or DH row each parameter belongs to."""
    urdf = (robot.imported or {}).get("format") == "urdf"
    lines = []
    for e in robot.chain:
        if e.param is None:
            continue
        where = f"URDF joint '{e.source}'" if urdf else f"DH row '{e.source}'"
        if e.joint is not None:
            what = f"offset of joint {e.joint} ({where}" + (", folded into its <origin> on export)" if urdf else ")")
        elif urdf:
            what = f"{where} <origin> (the segment it ends)"
        else:
            what = where
        lines.append(f"  {e.param:<7} {e.transform} nominal {e.value:g} {e.unit}: {what}")
    return lines


def run(args):
    from .cli_support import check_outputs, write_robot_file
    from .robot_file import dump_robot_toml

    if args.tool is None:
        raise UserError("--tool TOOL.toml is required: the complete and irreducible parameters depend on the "
                        "number of tool points (tool_points, tcp in the flange frame, mm)")
    check_outputs([("-o", args.output)], [("source file", args.source), ("tool file", args.tool)])
    reduction = import_robot(args.source, args.tool, format=args.format, base=args.base, flange=args.flange,
                             convention=args.dh_convention)
    robot = reduction.robot
    report = "\n".join([reduction.report(), "where each parameter comes from:"] + parameter_sources(robot))
    write_robot_file(dump_robot_toml(robot), report, args.output)
