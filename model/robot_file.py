"""Reading and writing SPEC's TOML robot files (``schema_version = 1``).

Every defect is reported as :class:`~model.errors.RobotFileError` naming the
file and the key (``chain[3].limits``), never as a traceback.
"""

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path

from .chain import TRANSFORMS, ChainElement
from .errors import RobotFileError, UnknownRobotError
from .ranges import MAX_JOINT_DEG, MAX_MODEL_LENGTH_MM

__all__ = ["BUILT_IN_ROBOTS", "load_robot", "robot_from_dict", "robot_to_dict", "dump_robot_toml"]

BUILT_IN_ROBOTS = ("kr270", "planar2r")

_TOP_KEYS = {
    "schema_version", "name", "description", "known", "tool_points", "tcp",
    "test_pose", "workcell", "chain", "nongeometric",
    "imported", "reduced_for_points", "plausible",
    "keep_out", "link_radius", "normals", "acceptance_deg",
}
_NONGEOMETRIC_KEYS = {"gravity", "harmonics", "masses", "payload", "gravity_direction", "values", "bounds",
                      "torque_geometry"}
_ELEMENT_KEYS = {"T", "value", "joint", "direction", "limits", "param", "bounds", "source"}
#: ``imported`` table: key -> allowed values (None: any non-empty string).
_IMPORTED_KEYS = {"format": ("urdf", "dh"), "file": None, "base": None, "flange": None,
                  "convention": ("standard", "modified")}
_KNOWN_GROUPS = ("base", "tool")


def load_robot(name_or_path):
    """Load a built-in robot by name or a robot TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        ``"kr270"``, ``"planar2r"`` or the path of a TOML file.

    Returns
    -------
    Robot
    """

    text_name = str(name_or_path)
    if text_name in BUILT_IN_ROBOTS:
        source = f"{text_name} (built-in)"
        text = resources.files("model.robots").joinpath(f"{text_name}.toml").read_text()
    else:
        path = Path(text_name)
        if not path.is_file():
            raise UnknownRobotError(
                f"{text_name}: no such robot; give a built-in name "
                f"({', '.join(BUILT_IN_ROBOTS)}) or the path of a robot TOML file"
            )
        source = str(path)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise RobotFileError(source, "file", f"cannot be read ({e})") from e
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RobotFileError(source, "toml", f"not valid TOML ({e})") from e
    return robot_from_dict(document, source=source)


#: no number in a robot file is larger in magnitude (mm, deg, kg, ...): 1e308 is a typo, not a robot.
_MAX_ANY = 1e6


def _number(source, key, x, limit=_MAX_ANY, unit=""):
    """A finite number of magnitude at most ``limit`` [``unit``] (model.ranges gives the physical ones)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise RobotFileError(source, key, f"expected a finite number, got {x!r}")
    if abs(x) > limit:
        raise RobotFileError(source, key, f"{float(x):g}{' ' + unit if unit else ''} is not physically sensible "
                                          f"(at most {limit:g}{' ' + unit if unit else ''} in magnitude)")
    return float(x)


def _vector(source, key, x, length=None, limit=_MAX_ANY, unit=""):
    if not isinstance(x, list):
        raise RobotFileError(source, key, f"expected a list of numbers, got {x!r}")
    if length is not None and len(x) != length:
        raise RobotFileError(source, key, f"expected {length} numbers, got {len(x)}")
    return [_number(source, f"{key}[{i}]", v, limit, unit) for i, v in enumerate(x)]


def _interval(source, key, x, strict, limit=_MAX_ANY, unit=""):
    lo, hi = _vector(source, key, x, 2, limit, unit)
    if (lo >= hi) if strict else (lo > hi):
        raise RobotFileError(source, key, f"reversed interval [{lo}, {hi}]: lower must be below upper")
    return (lo, hi)


def _element(source, i, raw):
    key = f"chain[{i}]"
    if not isinstance(raw, dict):
        raise RobotFileError(source, key, "expected a table such as { T = \"Tx\", value = 0.0 }")
    unknown = set(raw) - _ELEMENT_KEYS
    if unknown:
        raise RobotFileError(source, f"{key}.{sorted(unknown)[0]}",
                             f"unknown key; allowed: {', '.join(sorted(_ELEMENT_KEYS))}")
    if "T" not in raw:
        raise RobotFileError(source, f"{key}.T", "missing transform; one of Tx Ty Tz Rx Ry Rz")
    transform = raw["T"]
    if transform not in TRANSFORMS:
        raise RobotFileError(source, f"{key}.T",
                             f"unknown transform {transform!r}; one of Tx Ty Tz Rx Ry Rz")
    joint = raw.get("joint")
    if joint is not None and (isinstance(joint, bool) or not isinstance(joint, int) or joint < 1):
        raise RobotFileError(source, f"{key}.joint", f"expected a joint index >= 1, got {joint!r}")
    # Lengths (T elements, prismatic joints) and angles (R elements) in physically sensible ranges.
    limit, unit = (MAX_MODEL_LENGTH_MM, "mm") if TRANSFORMS[transform][0] == "T" else (MAX_JOINT_DEG, "deg")
    if "value" in raw:
        value = _number(source, f"{key}.value", raw["value"], limit, unit)
    elif joint is not None:
        value = 0.0
    else:
        raise RobotFileError(source, f"{key}.value", "missing value (mm or deg) of a fixed transform")
    direction = 1.0
    if "direction" in raw:
        if joint is None:
            raise RobotFileError(source, f"{key}.direction", "only a joint element has a direction")
        direction = _number(source, f"{key}.direction", raw["direction"])
        if direction not in (1.0, -1.0):
            raise RobotFileError(source, f"{key}.direction", f"expected +1 or -1, got {raw['direction']!r}")
    limits = None
    if joint is not None:
        if "limits" not in raw:
            raise RobotFileError(source, f"{key}.limits", f"missing limits [lo, hi] of joint {joint}")
        limits = _interval(source, f"{key}.limits", raw["limits"], strict=True, limit=limit, unit=unit)
    elif "limits" in raw:
        raise RobotFileError(source, f"{key}.limits", "only a joint element has limits")
    param = raw.get("param")
    if param is not None:
        if not isinstance(param, str) or not param or any(c in param for c in ".,= \t"):
            raise RobotFileError(source, f"{key}.param",
                                 f"expected a parameter name without '.', ',', '=' or spaces, got {param!r}")
    bounds = None
    if "bounds" in raw:
        if param is None:
            raise RobotFileError(source, f"{key}.bounds", "bounds need a param on the same element")
        bounds = _interval(source, f"{key}.bounds", raw["bounds"], strict=False, limit=limit, unit=unit)
    origin = raw.get("source")
    if origin is not None and (not isinstance(origin, str) or not origin):
        raise RobotFileError(source, f"{key}.source", f"expected the name of the URDF joint or DH row, got {origin!r}")
    return ChainElement(transform, value, joint, direction, limits, param, bounds, origin)


def robot_from_dict(document, source="<robot>"):
    """Validate a parsed robot document and build the :class:`~model.robot.Robot`."""
    from .robot import Robot

    if not isinstance(document, dict):
        raise RobotFileError(source, "document", "expected a TOML table")
    unknown = set(document) - _TOP_KEYS
    if unknown:
        raise RobotFileError(source, sorted(unknown)[0], f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    if document.get("schema_version") != 1:
        raise RobotFileError(source, "schema_version",
                             f"expected schema_version = 1, got {document.get('schema_version')!r}")
    name = document.get("name")
    if not isinstance(name, str) or not name:
        raise RobotFileError(source, "name", "missing robot name")
    description = document.get("description", "")
    if not isinstance(description, str):
        raise RobotFileError(source, "description", "expected a string")
    known = document.get("known", [])
    if not isinstance(known, list) or any(g not in _KNOWN_GROUPS for g in known):
        raise RobotFileError(source, "known", f"expected a list of \"base\", \"tool\", got {known!r}")

    chain_raw = document.get("chain")
    if not isinstance(chain_raw, list) or not chain_raw:
        raise RobotFileError(source, "chain", "missing chain: a list of elementary transforms")
    chain = [_element(source, i, raw) for i, raw in enumerate(chain_raw)]

    joints = sorted(e.joint for e in chain if e.joint is not None)
    if not joints:
        raise RobotFileError(source, "chain", "no joint element")
    seen = set()
    for i, e in enumerate(chain):
        if e.joint is not None:
            if e.joint in seen:
                raise RobotFileError(source, f"chain[{i}].joint", f"joint {e.joint} appears twice")
            seen.add(e.joint)
    for k in range(1, max(joints) + 1):
        if k not in seen:
            raise RobotFileError(source, "chain", f"joint index gap: joint {k} is missing "
                                                  f"(joints must be numbered 1..{max(joints)})")
    names = set()
    for i, e in enumerate(chain):
        if e.param is not None:
            if e.param in names:
                raise RobotFileError(source, f"chain[{i}].param", f"duplicate parameter name {e.param!r}")
            names.add(e.param)
    n_joints = len(joints)

    if "tool_points" not in document:
        raise RobotFileError(source, "tool_points", "missing reference points [[x, y, z], ...] in mm")
    tp = document["tool_points"]
    if not isinstance(tp, list) or not tp:
        raise RobotFileError(source, "tool_points", "expected a non-empty list of [x, y, z]")
    tool_points = [_vector(source, f"tool_points[{i}]", p, 3, MAX_MODEL_LENGTH_MM, "mm") for i, p in enumerate(tp)]
    if "tcp" in document:
        tcp = _vector(source, "tcp", document["tcp"], 3, MAX_MODEL_LENGTH_MM, "mm")
    else:
        tcp = [sum(c) / len(tool_points) for c in zip(*tool_points)]
    test_pose = None
    if "test_pose" in document:
        test_pose = _vector(source, "test_pose", document["test_pose"], n_joints, MAX_JOINT_DEG, "deg or mm")
    workcell = None
    if "workcell" in document:
        wc = document["workcell"]
        if not isinstance(wc, dict) or set(wc) != {"min", "max"}:
            raise RobotFileError(source, "workcell", "expected { min = [x, y, z], max = [x, y, z] } in mm")
        lo = _vector(source, "workcell.min", wc["min"], 3, MAX_MODEL_LENGTH_MM, "mm")
        hi = _vector(source, "workcell.max", wc["max"], 3, MAX_MODEL_LENGTH_MM, "mm")
        if any(a >= b for a, b in zip(lo, hi)):
            raise RobotFileError(source, "workcell", "reversed box: min must be below max on every axis")
        workcell = (lo, hi)
    keep_out, link_radius, normals, acceptance = _feasibility_keys(source, document, len(tool_points))
    nongeometric = None
    if "nongeometric" in document:
        nongeometric = _nongeometric(source, document["nongeometric"], tuple(chain), n_joints)
    imported, reduced_for_points = _import_keys(source, document, len(tool_points))
    plausible = None
    if "plausible" in document:
        plausible = _plausible(source, document["plausible"])
    robot = Robot(
        name=name, description=description, chain=tuple(chain), tool_points=tool_points,
        tcp=tcp, test_pose=test_pose, workcell=workcell, known=tuple(known), source=source,
        nongeometric=nongeometric, imported=imported, reduced_for_points=reduced_for_points,
        plausible=plausible,
        keep_out=keep_out, link_radius=link_radius, normals=normals, acceptance_deg=acceptance,
    )
    clash = set(robot.geometric_parameter_names) & set(robot.nongeometric_parameter_names)
    if clash:
        raise RobotFileError(source, "nongeometric", f"parameter name {sorted(clash)[0]!r} is also a chain "
                                                     "parameter; rename the chain's")
    return robot


#: keys of the ``plausible`` table (identify.plausibility gives their defaults and meaning).
_PLAUSIBLE_KEYS = ("length_mm", "angle_deg", "joint_offset_deg")


def _plausible(source, raw):
    """``plausible = {length_mm = 10.0, angle_deg = 2.0, joint_offset_deg = 5.0}``: positive limits."""
    if not isinstance(raw, dict):
        raise RobotFileError(source, "plausible", "expected { length_mm = 10.0, angle_deg = 2.0, "
                                                  "joint_offset_deg = 5.0 }")
    unknown = set(raw) - set(_PLAUSIBLE_KEYS)
    if unknown:
        raise RobotFileError(source, f"plausible.{sorted(unknown)[0]}",
                             f"unknown key; allowed: {', '.join(_PLAUSIBLE_KEYS)}")
    out = {}
    for key in _PLAUSIBLE_KEYS:
        if key in raw:
            v = _number(source, f"plausible.{key}", raw[key])
            if not v > 0:
                raise RobotFileError(source, f"plausible.{key}", f"expected a limit > 0, got {raw[key]!r}")
            out[key] = v
    return out


def _joint_index(source, key, x, n_joints):
    if isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= n_joints:
        raise RobotFileError(source, key, f"expected a joint index 1..{n_joints}, got {x!r}")
    return x


def _nongeometric(source, raw, chain, n_joints):
    """The ``[nongeometric]`` table -> NonGeometricModel (model.nongeometric)."""
    from .nongeometric import Mass, NonGeometricModel, default_gravity_joints

    if not isinstance(raw, dict):
        raise RobotFileError(source, "nongeometric", "expected a table (gravity, harmonics, masses, payload)")
    unknown = set(raw) - _NONGEOMETRIC_KEYS
    if unknown:
        raise RobotFileError(source, f"nongeometric.{sorted(unknown)[0]}",
                             f"unknown key; allowed: {', '.join(sorted(_NONGEOMETRIC_KEYS))}")
    joint_kind = {e.joint: e.kind for e in chain if e.joint is not None}

    def revolute(key, j):
        if joint_kind[j] != "R":
            raise RobotFileError(source, key, f"joint {j} is prismatic; gravity compliance and harmonics "
                                              "are modelled for revolute joints")
        return j

    masses = []
    for i, m in enumerate(raw.get("masses", [])):
        key = f"nongeometric.masses[{i}]"
        if not isinstance(m, dict) or set(m) != {"link", "mass", "com"}:
            raise RobotFileError(source, key, "expected { link = J, mass = KG, com = [x, y, z] } (mm)")
        mass = _number(source, f"{key}.mass", m["mass"])
        if mass < 0:
            raise RobotFileError(source, f"{key}.mass", f"expected a mass >= 0 kg, got {mass}")
        masses.append(Mass(_joint_index(source, f"{key}.link", m["link"], n_joints), mass,
                           tuple(_vector(source, f"{key}.com", m["com"], 3))))
    payload = None
    if "payload" in raw:
        pl = raw["payload"]
        if not isinstance(pl, dict) or not {"mass"} <= set(pl) <= {"mass", "com"}:
            raise RobotFileError(source, "nongeometric.payload", "expected { mass = KG, com = [x, y, z] } (mm in F)")
        if not masses:
            raise RobotFileError(source, "nongeometric.payload", "a payload needs the link masses "
                                 "(masses = [...]); without them the lumped coefficient includes the payload")
        mass = _number(source, "nongeometric.payload.mass", pl["mass"])
        if mass < 0:
            raise RobotFileError(source, "nongeometric.payload.mass", f"expected a mass >= 0 kg, got {mass}")
        payload = Mass(None, mass, tuple(_vector(source, "nongeometric.payload.com", pl.get("com", [0, 0, 0]), 3)))
    direction = (0.0, 0.0, -1.0)
    if "gravity_direction" in raw:
        direction = _vector(source, "nongeometric.gravity_direction", raw["gravity_direction"], 3)
        if math.hypot(*direction) == 0:
            raise RobotFileError(source, "nongeometric.gravity_direction", "expected a non-zero vector")
    harmonics = []
    for i, h in enumerate(raw.get("harmonics", [])):
        key = f"nongeometric.harmonics[{i}]"
        if not isinstance(h, dict) or set(h) != {"joint", "orders"}:
            raise RobotFileError(source, key, "expected { joint = J, orders = [1, 2] }")
        j = revolute(key, _joint_index(source, f"{key}.joint", h["joint"], n_joints))
        orders = h["orders"]
        if not isinstance(orders, list) or any(isinstance(k, bool) or not isinstance(k, int) or k < 0
                                               for k in orders) or len(set(orders)) != len(orders):
            raise RobotFileError(source, f"{key}.orders", f"expected distinct integer orders >= 0, got {orders!r}")
        harmonics += [(j, k) for k in orders if (j, k) not in harmonics]
    base = NonGeometricModel.for_chain(chain, masses=masses, payload=payload, gravity_direction=direction)
    if "gravity" in raw:
        g = raw["gravity"]
        if not isinstance(g, list) or len(set(map(str, g))) != len(g):
            raise RobotFileError(source, "nongeometric.gravity", f"expected a list of distinct joints, got {g!r}")
        gravity = [revolute("nongeometric.gravity", _joint_index(source, "nongeometric.gravity", j, n_joints))
                   for j in g]
    else:
        limits = [e.limits for e in sorted((e for e in chain if e.joint is not None), key=lambda e: e.joint)]
        gravity = default_gravity_joints(base, limits)
    names = NonGeometricModel.for_chain(chain, gravity_joints=sorted(gravity), harmonics=harmonics).term_names
    values, bounds = {}, {}
    for key, target in (("values", values), ("bounds", bounds)):
        table = raw.get(key, {})
        if not isinstance(table, dict):
            raise RobotFileError(source, f"nongeometric.{key}", "expected a table name = value")
        for name, v in table.items():
            if name not in names:
                raise RobotFileError(source, f"nongeometric.{key}.{name}",
                                     f"not a term of this model; its terms: {', '.join(names) or 'none'}")
            target[name] = (_number(source, f"nongeometric.{key}.{name}", v) if key == "values" else
                            _interval(source, f"nongeometric.{key}.{name}", v, strict=False))
    model = NonGeometricModel.for_chain(chain, gravity_joints=sorted(gravity), harmonics=harmonics,
                                        masses=masses, payload=payload, gravity_direction=direction,
                                        values=values, bounds=bounds)
    if "torque_geometry" in raw:
        reference = _vector(source, "nongeometric.torque_geometry", raw["torque_geometry"], len(chain))
        model = dataclasses.replace(model, reference_values=tuple(reference))
    return model


def nongeometric_to_dict(ng, chain=None):
    """The ``[nongeometric]`` table of a NonGeometricModel (every key explicit).

    ``torque_geometry`` (the element values the torques are computed on) is written when it
    differs from ``chain``'s values (a calibrated robot keeps its nominal torques exactly).
    """
    out = {"gravity": [int(j) for j in ng.gravity_joints]}
    harmonics = {}
    for j, k in ng.harmonics:
        harmonics.setdefault(j, []).append(int(k))
    out["harmonics"] = [{"joint": int(j), "orders": k} for j, k in harmonics.items()]
    if ng.masses:
        out["masses"] = [{"link": int(m.link), "mass": float(m.mass), "com": [float(v) for v in m.com]}
                         for m in ng.masses]
    if ng.payload is not None:
        out["payload"] = {"mass": float(ng.payload.mass), "com": [float(v) for v in ng.payload.com]}
    out["gravity_direction"] = [float(v) for v in ng.gravity_direction]
    out["values"] = {n: float(v) for n, v in zip(ng.term_names, ng.nominal)}
    if ng.bounds:
        out["bounds"] = {n: [float(v) for v in b] for n, b in ng.bounds.items()}
    if chain is not None and tuple(float(e.value) for e in chain) != tuple(ng.reference_values):
        out["torque_geometry"] = [float(v) for v in ng.reference_values]
    return out


def _import_keys(source, document, n_points):
    """``imported`` (where an imported robot came from) and ``reduced_for_points`` (the
    number of tool points its parameter set is irreducible for), validated."""
    imported = document.get("imported")
    if imported is not None:
        if not isinstance(imported, dict) or "format" not in imported or "file" not in imported:
            raise RobotFileError(source, "imported", "expected { format = \"urdf\" or \"dh\", file = \"...\", ... }")
        for k, v in imported.items():
            if k not in _IMPORTED_KEYS:
                raise RobotFileError(source, f"imported.{k}", f"unknown key; allowed: {', '.join(_IMPORTED_KEYS)}")
            allowed = _IMPORTED_KEYS[k]
            if not isinstance(v, str) or not v or (allowed is not None and v not in allowed):
                what = " or ".join(allowed) if allowed else "a non-empty string"
                raise RobotFileError(source, f"imported.{k}", f"expected {what}, got {v!r}")
        imported = dict(imported)
    count = document.get("reduced_for_points")
    if count is not None:
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise RobotFileError(source, "reduced_for_points", f"expected a number of tool points >= 1, got {count!r}")
        if count != n_points:
            raise RobotFileError(source, "tool_points",
                                 f"{n_points} tool point(s), but the parameters were reduced for {count} "
                                 f"(reduced_for_points): the irreducible set depends on the number of points; "
                                 f"import or reduce the robot again with this tool")
    return imported, count


def _feasibility_keys(source, document, n_points):
    """``keep_out`` boxes, ``link_radius`` [mm], tool ``normals`` and ``acceptance_deg`` [deg]
    (SPEC, Design feasibility), validated."""
    raw = document.get("keep_out", [])
    if not isinstance(raw, list):
        raise RobotFileError(source, "keep_out", "expected a list of { min = [x, y, z], max = [x, y, z] } in mm")
    keep_out = []
    for i, box in enumerate(raw):
        key = f"keep_out[{i}]"
        if not isinstance(box, dict) or set(box) != {"min", "max"}:
            raise RobotFileError(source, key, "expected { min = [x, y, z], max = [x, y, z] } in mm")
        lo = _vector(source, f"{key}.min", box["min"], 3)
        hi = _vector(source, f"{key}.max", box["max"], 3)
        if any(a >= b for a, b in zip(lo, hi)):
            raise RobotFileError(source, key, "reversed box: min must be below max on every axis")
        keep_out.append((lo, hi))
    link_radius = 50.0
    if "link_radius" in document:
        link_radius = _number(source, "link_radius", document["link_radius"])
        if link_radius < 0:
            raise RobotFileError(source, "link_radius", f"expected a radius >= 0 in mm, got {link_radius:g}")
    normals = None
    if "normals" in document:
        raw = document["normals"]
        if not isinstance(raw, list) or len(raw) != n_points:
            raise RobotFileError(source, "normals", f"expected one unit vector [x, y, z] in F per tool point "
                                                    f"({n_points})")
        normals = [_vector(source, f"normals[{i}]", v, 3) for i, v in enumerate(raw)]
        for i, v in enumerate(normals):
            if abs(math.sqrt(sum(c * c for c in v)) - 1.0) > 1e-3:
                raise RobotFileError(source, f"normals[{i}]", "expected a unit vector (length 1)")
    acceptance = 30.0
    if "acceptance_deg" in document:
        acceptance = _number(source, "acceptance_deg", document["acceptance_deg"])
        if not 0.0 < acceptance <= 180.0:
            raise RobotFileError(source, "acceptance_deg", f"expected an angle in (0, 180] deg, got {acceptance:g}")
    return tuple(keep_out), link_radius, normals, acceptance


def robot_to_dict(robot):
    """The robot as a TOML/JSON-ready document following SPEC's schema."""
    chain = []
    for e in robot.chain:
        item = {"T": e.transform}
        if e.joint is None or e.value != 0.0:
            item["value"] = float(e.value)
        if e.joint is not None:
            item["joint"] = int(e.joint)
            if e.direction != 1.0:
                item["direction"] = int(e.direction)
            item["limits"] = [float(v) for v in e.limits]
        if e.param is not None:
            item["param"] = e.param
        if e.bounds is not None:
            item["bounds"] = [float(v) for v in e.bounds]
        if e.source is not None:
            item["source"] = e.source
        chain.append(item)
    document = {
        "schema_version": 1,
        "name": robot.name,
        "description": robot.description,
        "known": list(robot.known),
        "tool_points": [[float(v) for v in p] for p in robot.tool_points],
        "tcp": [float(v) for v in robot.tcp],
    }
    if robot.test_pose is not None:
        document["test_pose"] = [float(v) for v in robot.test_pose]
    if robot.workcell is not None:
        document["workcell"] = {"min": [float(v) for v in robot.workcell[0]],
                                "max": [float(v) for v in robot.workcell[1]]}
    if robot.reduced_for_points is not None:
        document["reduced_for_points"] = int(robot.reduced_for_points)
    if robot.imported is not None:
        document["imported"] = dict(robot.imported)
    if robot.plausible is not None:
        document["plausible"] = {k: float(v) for k, v in robot.plausible.items()}
    if robot.keep_out:
        document["keep_out"] = [{"min": [float(v) for v in lo], "max": [float(v) for v in hi]}
                                for lo, hi in robot.keep_out]
    if robot.link_radius != 50.0:
        document["link_radius"] = float(robot.link_radius)
    if robot.normals is not None:
        document["normals"] = [[float(v) for v in n] for n in robot.normals]
    if robot.acceptance_deg != 30.0:
        document["acceptance_deg"] = float(robot.acceptance_deg)
    document["chain"] = chain
    if robot.nongeometric is not None:
        document["nongeometric"] = nongeometric_to_dict(robot.nongeometric, robot.chain)
    return document


def _inline_toml(value):
    """One TOML value on one line: lists as arrays, mappings as inline tables."""
    import tomli_w

    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_inline_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_inline_toml(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def dump_robot_toml(robot):
    """SPEC's TOML text of ``robot``: the layout of the built-in files, chain last, one element a line.

    Every value is inline (no ``[table]`` sections), so the text reads back
    with :func:`load_robot` to the same robot.
    """
    document = robot_to_dict(robot)
    lines = []
    for key, value in document.items():
        if key in ("chain", "nongeometric"):
            continue
        if key == "tool_points":
            lines += ["tool_points = ["] + [f"  {_inline_toml(p)}," for p in value] + ["]"]
        else:
            lines.append(f"{key} = {_inline_toml(value)}")
    lines += ["", "chain = ["] + [f"  {_inline_toml(item)}," for item in document["chain"]] + ["]"]
    if "nongeometric" in document:
        lines += ["", "[nongeometric]"] + [f"{k} = {_inline_toml(v)}" for k, v in document["nongeometric"].items()]
    return "\n".join(lines) + "\n"
