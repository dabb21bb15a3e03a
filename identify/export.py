r"""The calibrated robot out of robocal: a robot TOML file, or the source URDF with calibrated origins.

TOML: the identified robot (:meth:`~model.robot.Robot.calibrated`) with its
values as the nominal ones; each bound on a deviation is shifted by the
identified deviation d, :math:`[lo - d, hi - d]`, so that it still bounds the
same absolute values; the ``plausible`` limits (magnitudes of a deviation)
stay centred on the new nominal.

URDF: with :math:`W_k` the frame after joint element k of the robot file's
chain at q = 0 (joint offsets included) and :math:`C_k` the URDF child frame
of movable joint k at q = 0, the nominal robot gives the constant
:math:`X_k = W_k^{-1} C_k` (the axis alignment of the import). The calibrated
child frames are :math:`C'_k = W'_k X_k`, and joint k's new origin is

.. math:: \mathrm{Origin}'_k = (C'_{k-1} F_k)^{-1} C'_k,

:math:`F_k` the (unchanged) fixed joints between the two movable joints, so
that the URDF's flange follows the identified chain exactly at every q,
joint offsets folded into the origins. Only the ``xyz``/``rpy`` attribute text
of those ``<origin>`` elements changes (located with expat, which reports
byte offsets); comments, links, meshes, limits and unknown tags stay byte for
byte. The result is read back with yourdfpy and its flange checked against
the identified robot.
"""

import math
import re
import xml.parsers.expat

import numpy as np

from model.errors import SolverError, UserError
from model.rotations import rotation_from_vector, rpy_from_rotation, vector_from_rotation

__all__ = ["calibrated_robot", "calibrated_toml", "UrdfExport", "calibrated_urdf", "station_toml",
           "chain_frames_at_zero"]

_MM_PER_M = 1000.0
_DEG = math.pi / 180.0


def calibrated_robot(model, result_path="result.json"):
    """The identified robot as a nominal robot: values, tool points, TCP; bounds shifted; ``<name>_calibrated``.

    Parameters
    ----------
    model : identify.compensate.CalibratedModel
    """
    import dataclasses

    robot = model.identified_robot()
    deviation = dict(zip(model.nominal.parameter_names, model.deviations))
    chain = []
    for e in robot.chain:
        if e.param is not None and e.bounds is not None:
            d = float(deviation[e.param])
            e = dataclasses.replace(e, bounds=(e.bounds[0] - d, e.bounds[1] - d))
        chain.append(e)
    changes = {}
    ng = robot.nongeometric
    if ng is not None and ng.bounds:
        changes["nongeometric"] = dataclasses.replace(ng, bounds={
            n: (lo - float(deviation.get(n, 0.0)), hi - float(deviation.get(n, 0.0))) for n, (lo, hi) in ng.bounds.items()})
    description = f"{model.nominal.name} calibrated from {result_path} (python -m identify export)"
    return robot.replace(chain=tuple(chain), name=f"{model.nominal.name}_calibrated", description=description,
                         **changes)


def calibrated_toml(model, result_path="result.json"):
    """The TOML text of :func:`calibrated_robot`."""
    from model.robot_file import dump_robot_toml

    return dump_robot_toml(calibrated_robot(model, result_path))


def _element_matrix(transform, value):
    """4x4 of one elementary transform, value [mm or deg]."""
    T = np.eye(4)
    axis = "xyz".index(transform[1])
    if transform[0] == "T":
        T[axis, 3] = value
    else:
        c, s = math.cos(value * _DEG), math.sin(value * _DEG)
        i, j = (axis + 1) % 3, (axis + 2) % 3
        T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def chain_frames_at_zero(robot):
    """Frames [mm] at q = 0: after each joint element (joint 1 first), and the flange.

    Returns
    -------
    after_joint : list of array (4, 4)
    flange : array (4, 4)
    """
    T = np.eye(4)
    after = {}
    for e in robot.chain:
        T = T @ _element_matrix(e.transform, e.value)
        if e.joint is not None:
            after[e.joint] = T.copy()
    return [after[k] for k in sorted(after)], T


def _origin_mm(joint):
    """A UrdfJoint's origin with its translation in mm."""
    T = np.array(joint.origin, dtype=float)
    T[:3, 3] *= _MM_PER_M
    return T


def _motion(joint, q):
    """URDF motion of a joint at q [deg or mm], 4x4 [mm]."""
    T = np.eye(4)
    if joint.type == "prismatic":
        T[:3, 3] = joint.axis * q
    elif joint.type in ("revolute", "continuous"):
        T[:3, :3] = rotation_from_vector(joint.axis * q * _DEG)
    return T


def urdf_flange(chain, q, origins=None):
    """Flange pose [mm] of a UrdfChain at joint values q [deg or mm], 4x4 product of origins and motions."""
    T, k = np.eye(4), 0
    for j in chain.joints:
        T = T @ (origins[j.name] if origins and j.name in origins else _origin_mm(j))
        if j.type != "fixed":
            T = T @ _motion(j, q[k])
            k += 1
    return T


class UrdfExport:
    """Outcome of :func:`calibrated_urdf`.

    Attributes
    ----------
    text : bytes
        The edited URDF.
    changed : list of str
        Joints whose ``<origin>`` was rewritten.
    offsets_folded : list of str
        Joint offset parameters (``dqK``) folded into those origins.
    flange_error : float, [mm]
        Largest distance between the written URDF's flange (read back with
        yourdfpy) and the identified robot's, over the check configurations.
    """

    def __init__(self, text, changed, offsets_folded, flange_error):
        self.text, self.changed, self.offsets_folded, self.flange_error = text, changed, offsets_folded, flange_error


def _origin_attributes(T_mm):
    # Rounded to 1e-13 m (1e-10 mm) and 1e-15 rad: no 1e-17 noise in the file, errors far below 1e-6 mm.
    xyz = np.round(T_mm[:3, 3] / _MM_PER_M, 13)
    rpy = np.round(rpy_from_rotation(T_mm[:3, :3]), 15)
    fmt = lambda v: repr(float(v)) if v != 0.0 else "0"   # noqa: E731  (no "-0.0")
    return " ".join(fmt(v) for v in xyz), " ".join(fmt(v) for v in rpy)


def _locate_origins(data, path):
    """Byte spans of each top-level joint's start tag and of its ``<origin>`` start tag."""
    parser = xml.parsers.expat.ParserCreate()
    depth, current = [0], [None]
    spans = {}

    def start(name, attributes):
        depth[0] += 1
        if depth[0] == 2 and name == "joint":
            current[0] = attributes.get("name")
            spans[current[0]] = {"joint": parser.CurrentByteIndex, "origin": None}
        elif depth[0] == 3 and name == "origin" and current[0] is not None:
            spans[current[0]]["origin"] = parser.CurrentByteIndex

    def end(name):
        if depth[0] == 2:
            current[0] = None
        depth[0] -= 1

    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as e:
        raise UserError(f"{path}: line {e.lineno}, column {e.offset}: malformed XML "
                        f"({xml.parsers.expat.ErrorString(e.code)})") from None
    return spans


def _tag_end(data, start):
    """Index just past the ``>`` closing the start tag at ``start`` (quotes respected)."""
    quote = None
    for i in range(start, len(data)):
        c = data[i:i + 1]
        if quote:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return i + 1
    raise UserError("unterminated tag")


def _set_attribute(tag, name, value):
    """The start tag ``tag`` (bytes) with attribute ``name`` set to ``value``, all else unchanged."""
    pattern = re.compile(rb"(\s" + name.encode() + rb"\s*=\s*)([\"'])(.*?)\2", re.S)
    if pattern.search(tag):
        return pattern.sub(lambda m: m.group(1) + m.group(2) + value.encode() + m.group(2), tag, count=1)
    close = len(tag) - (2 if tag.endswith(b"/>") else 1)
    return tag[:close].rstrip() + b" " + name.encode() + b'="' + value.encode() + b'"' + tag[close:]


def _edit_origins(data, path, new_origins):
    """``data`` with the origins of ``new_origins`` (joint name -> (xyz, rpy) text) rewritten."""
    spans = _locate_origins(data, path)
    edits = []
    for name, (xyz, rpy) in new_origins.items():
        span = spans[name]
        if span["origin"] is not None:
            a = span["origin"]
            b = _tag_end(data, a)
            tag = _set_attribute(_set_attribute(data[a:b], "xyz", xyz), "rpy", rpy)
            edits.append((a, b, tag))
        else:
            a = span["joint"]
            b = _tag_end(data, a)
            line_start = data.rfind(b"\n", 0, a) + 1
            indent = re.match(rb"[ \t]*", data[line_start:a]).group(0)
            tag = b"\n" + indent + b'  <origin xyz="' + xyz.encode() + b'" rpy="' + rpy.encode() + b'"/>'
            edits.append((b, b, tag))
    for a, b, tag in sorted(edits, reverse=True):
        data = data[:a] + tag + data[b:]
    return data


def _same(T1, T2, tol_mm=1e-9, tol_rot=1e-12):
    return (np.max(np.abs(T1[:3, 3] - T2[:3, 3])) <= tol_mm and
            np.max(np.abs(T1[:3, :3] - T2[:3, :3])) <= tol_rot)


def calibrated_urdf(model, urdf_path, *, check_configs=20, seed=0, check_tol_mm=1e-6):
    """The source URDF with the calibrated joint origins (see the module docstring).

    Parameters
    ----------
    model : identify.compensate.CalibratedModel
    urdf_path : str or Path
        The URDF the robot was imported from.
    check_configs : int
        Random configurations at which the URDF is checked, before (against the
        nominal robot) and after (read back with yourdfpy, against the identified one).
    check_tol_mm : float, [mm]

    Raises
    ------
    UserError
        The URDF is not the one the robot was imported from (other joints, or a
        flange more than ``check_tol_mm`` from the nominal robot's).
    SolverError
        The written URDF, read back, misses the identified flange by more than ``check_tol_mm``.
    """
    from model.identifiability import random_configurations
    from model.urdf_import import read_urdf_chain

    nominal = model.nominal
    identified = model.identified_robot()
    imported = nominal.imported or {}
    base = imported.get("base") if imported.get("format") == "urdf" else None
    flange = imported.get("flange") if imported.get("format") == "urdf" else None
    chain = read_urdf_chain(urdf_path, base, flange)
    movable = chain.movable
    sources = [e.source for e in nominal.joint_elements]
    if [j.name for j in movable] != sources:
        raise UserError(f"{urdf_path}: its joints from '{chain.base}' to '{chain.flange}' "
                        f"({', '.join(j.name for j in movable)}) are not the robot's "
                        f"({', '.join(str(s) for s in sources)}); give the URDF the robot was imported from")
    rng = np.random.default_rng(seed)
    q = random_configurations(nominal, check_configs, rng)
    R, o = nominal.flange_pose(q)
    miss = max(float(np.linalg.norm(urdf_flange(chain, qk)[:3, 3] - ok)) for qk, ok in zip(q, o))
    if miss > check_tol_mm:
        raise UserError(f"{urdf_path}: its flange is {miss:.3g} mm from the robot's nominal one: not the URDF "
                        f"the robot was imported from")

    after_nominal, _ = chain_frames_at_zero(nominal)
    after_identified, flange_identified = chain_frames_at_zero(identified)
    new_origins, changed = {}, []
    frame, k = np.eye(4), 0        # calibrated frame of the current link (base frame, at q = 0)
    nominal_frame = np.eye(4)      # the same, nominal
    child = np.eye(4)              # calibrated child frame C'_k of the last movable joint
    pending = []                   # fixed joints since the last movable one
    for j in chain.joints:
        if j.type == "fixed":
            pending.append(j)
            frame = frame @ _origin_mm(j)
            nominal_frame = nominal_frame @ _origin_mm(j)
            continue
        nominal_frame = nominal_frame @ _origin_mm(j)
        X = np.linalg.inv(after_nominal[k]) @ nominal_frame
        calibrated = after_identified[k] @ X
        origin = np.linalg.inv(frame) @ calibrated
        if not _same(origin, _origin_mm(j)):
            new_origins[j.name] = origin
        frame = child = calibrated
        pending, k = [], k + 1
    # The flange: fixed joints after the last movable one carry whatever the tool segment changed.
    rest = np.linalg.inv(child) @ flange_identified
    fixed_product = np.eye(4)
    for j in pending:
        fixed_product = fixed_product @ _origin_mm(j)
    if not _same(rest, fixed_product):
        if not pending:
            raise UserError(f"{urdf_path}: the calibrated segment after joint '{movable[-1].name}' changed and "
                            f"the URDF has no fixed joint to the flange to carry it")
        head = np.eye(4)
        for j in pending[:-1]:
            head = head @ _origin_mm(j)
        new_origins[pending[-1].name] = np.linalg.inv(head) @ rest

    data = open(urdf_path, "rb").read()
    text = {name: _origin_attributes(T) for name, T in new_origins.items()}
    edited = _edit_origins(data, urdf_path, text)
    changed = [j.name for j in chain.joints if j.name in new_origins]
    error = _check_written(edited, chain, identified, q, check_tol_mm)
    folded = [e.param for e in nominal.joint_elements if e.param is not None and
              e.source in new_origins]
    return UrdfExport(edited, changed, folded, error)


def _check_written(data, chain, identified, q, tol_mm):
    """Read the edited URDF back with yourdfpy; largest flange distance [mm] from the identified robot."""
    import io
    import logging

    import yourdfpy

    logger = logging.getLogger("yourdfpy")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        urdf = yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=True, load_meshes=False)
    finally:
        logger.setLevel(level)
    names = [j.name for j in chain.movable]
    R, o = identified.flange_pose(q)
    worst = 0.0
    for qk, Rk, ok in zip(q, R, o):
        cfg = {n: (v / _MM_PER_M if j.type == "prismatic" else v * _DEG)
               for n, v, j in zip(names, qk, chain.movable)}
        urdf.update_cfg(cfg)
        T = urdf.get_transform(chain.flange, chain.base)
        worst = max(worst, float(np.linalg.norm(T[:3, 3] * _MM_PER_M - ok)))
        # The flange's orientation too, as the displacement of a point 1 m from the flange [mm].
        worst = max(worst, float(np.max(np.abs(T[:3, :3] - Rk))) * _MM_PER_M)
    if not worst <= tol_mm:
        raise SolverError(f"the written URDF's flange is {worst:.3g} mm from the identified robot's "
                          f"(limit {tol_mm:g} mm): not written")
    return worst


def station_toml(stations, result_path):
    """The identified station transforms as TOML text (``--tracker-to-base``).

    ``stations``: list of result.json station entries (``id``, ``translation`` [mm], ``rotation`` [deg]).
    """
    lines = [f"# Tracker stations identified in {result_path} (python -m identify export).",
             "# base_to_tracker: y_tracker = translation + R(rotation) p_base (SPEC's station pose);",
             "# tracker_to_base: its inverse, p_base = translation + R(rotation) y_tracker.",
             "# mm, rotation vectors in deg; urdf_origin: the same base_to_tracker as a URDF <origin>",
             "# of a fixed joint with the tracker as parent and the robot base link as child (m, rad).", ""]
    for s in stations:
        t = np.array(s["translation"], dtype=float)
        R = rotation_from_vector(np.array(s["rotation"], dtype=float) * _DEG)
        t_inv = -R.T @ t
        r_inv = vector_from_rotation(R.T) / _DEG
        xyz = " ".join(repr(float(v)) for v in t / _MM_PER_M)
        rpy = " ".join(repr(float(v)) for v in rpy_from_rotation(R))
        fl = lambda a: "[" + ", ".join(repr(float(v)) for v in a) + "]"   # noqa: E731
        lines += ["[[station]]", f'id = "{s["id"]}"',
                  f"base_to_tracker = {{ translation = {fl(t)}, rotation = {fl(s['rotation'])} }}",
                  f"tracker_to_base = {{ translation = {fl(t_inv)}, rotation = {fl(r_inv)} }}",
                  f'urdf_origin = {{ xyz = "{xyz}", rpy = "{rpy}" }}', ""]
    return "\n".join(lines)
