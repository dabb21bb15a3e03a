r"""A URDF's serial chain as a joint structure of elementary transforms (SPEC, Robot import).

The chain from the ``base`` link to the ``flange`` link is

.. math::
    T = \prod_{j} \mathrm{Origin}_j \cdot M_j(q_j), \qquad
    \mathrm{Origin}_j = T_x T_y T_z(xyz)\; R_z(y) R_y(p) R_x(r),

with :math:`M_j` the identity for a fixed joint (folded in), a rotation about
the joint's ``axis`` for a revolute or continuous joint and a translation
along it for a prismatic one. An axis :math:`a` that is no coordinate axis is
written with elementary rotations: for the coordinate axis :math:`e_k`
nearest to it (sign s), :math:`A = R_i(\alpha) R_j(\beta)` with
:math:`A e_k = s a` ((i, j, k) cyclic), and
:math:`\mathrm{Rot}(a, q) = A\, R_k(s q)\, A^T`. Units: the URDF's m and rad
become mm and deg. Every element records the URDF joint it came from
(``source``). yourdfpy reads the model (imported lazily: it pulls in trimesh);
a strict XML parse first gives one-line errors that name the element.
"""

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import RobotFileError
from .rotations import rpy_from_rotation

__all__ = ["UrdfJoint", "UrdfChain", "read_urdf_chain", "axis_alignment", "origin_elements",
           "joint_elements", "urdf_chain_elements", "MM_PER_M"]

MM_PER_M = 1000.0
_MOVABLE = ("revolute", "continuous", "prismatic")
_TYPES = _MOVABLE + ("fixed", "floating", "planar")
_AXES = "xyz"


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of the chain as yourdfpy reads it (SI units).

    Attributes
    ----------
    name, type, parent, child : str
    origin : array, shape (4, 4), [m]
        Parent link frame to joint frame (the child link frame at q = 0).
    axis : array, shape (3,)
        Unit axis in the joint frame.
    limits : (lo, hi) [rad or m] or None
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    limits: tuple | None


@dataclass(frozen=True)
class UrdfChain:
    """The joints from ``base`` to ``flange``, base first.

    Attributes
    ----------
    path : str
    robot_name, base, flange : str
    joints : tuple of UrdfJoint
    """

    path: str
    robot_name: str
    base: str
    flange: str
    joints: tuple

    @property
    def movable(self):
        """The actuated joints, in chain order."""
        return tuple(j for j in self.joints if j.type in _MOVABLE)


def _numbers(path, where, text, count):
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RobotFileError(path, where, f"expected {count} finite numbers, got {text!r}")
    return values


def _check_xml(path, text):
    """Strict parse and the checks yourdfpy does not make: returns {joint name: element}, links."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        line, column = e.position
        raise RobotFileError(path, f"line {line}, column {column}",
                             f"malformed XML ({str(e).split(':')[0]})") from None
    if root.tag != "robot":
        raise RobotFileError(path, f"<{root.tag}>", "expected a URDF whose root element is <robot>")
    links = {}
    for i, link in enumerate(root.findall("link")):
        name = link.get("name")
        if not name:
            raise RobotFileError(path, f"<link> #{i + 1}", "missing name attribute")
        if name in links:
            raise RobotFileError(path, f"link '{name}'", "defined twice")
        links[name] = link
    joints, child_of = {}, {}
    for i, joint in enumerate(root.findall("joint")):
        name = joint.get("name")
        if not name:
            raise RobotFileError(path, f"<joint> #{i + 1}", "missing name attribute")
        where = f"joint '{name}'"
        if name in joints:
            raise RobotFileError(path, where, "defined twice")
        kind = joint.get("type")
        if kind not in _TYPES:
            raise RobotFileError(path, f"{where} type", f"unknown joint type {kind!r}; URDF has "
                                                        f"{', '.join(_TYPES)}")
        for tag in ("parent", "child"):
            element = joint.find(tag)
            link = None if element is None else element.get("link")
            if not link:
                raise RobotFileError(path, f"{where} <{tag}>", "missing <" + tag + " link=\"...\"/>")
            if link not in links:
                raise RobotFileError(path, f"{where} <{tag} link='{link}'>", "no such link in the URDF")
        child = joint.find("child").get("link")
        if child in child_of:
            raise RobotFileError(path, f"{where} <child link='{child}'>",
                                 f"link '{child}' is also the child of joint '{child_of[child]}': a closed "
                                 f"chain; robocal calibrates serial chains (a tree of links)")
        child_of[child] = name
        for tag, attribute in (("origin", "xyz"), ("origin", "rpy"), ("axis", "xyz")):
            element = joint.find(tag)
            if element is not None and element.get(attribute) is not None:
                _numbers(path, f"{where} <{tag} {attribute}>", element.get(attribute), 3)
        axis = joint.find("axis")
        if kind in _MOVABLE and axis is not None and axis.get("xyz") is not None:
            if not any(_numbers(path, f"{where} <axis xyz>", axis.get("xyz"), 3)):
                raise RobotFileError(path, f"{where} <axis xyz>", "zero axis: give the joint's direction")
        limit = joint.find("limit")
        if limit is not None:
            for attribute in ("lower", "upper"):
                if limit.get(attribute) is not None:
                    _numbers(path, f"{where} <limit {attribute}>", limit.get(attribute), 1)
        joints[name] = joint
    return joints, links


def _load_yourdfpy(path):
    """yourdfpy's model, without meshes or scene graph (imported here: it pulls in trimesh)."""
    import logging

    import yourdfpy

    logger = logging.getLogger("yourdfpy")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as e:  # yourdfpy raises whatever its parser meets
        raise RobotFileError(path, "URDF", f"yourdfpy cannot read it ({type(e).__name__}: {e})") from None
    finally:
        logger.setLevel(level)


def read_urdf_chain(path, base=None, flange=None):
    """The joints of a URDF from ``base`` (default: the root link) to ``flange`` (default:
    the only leaf below the base).

    Raises
    ------
    RobotFileError
        One line naming the file and the element: malformed XML, a missing link,
        a flange not below the base, several roots or leaves, a mimic joint or an
        unsupported joint type on the chain, revolute or prismatic limits missing
        or reversed, NaN.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as e:
        raise RobotFileError(path, "file", f"cannot be read ({e.strerror or e})") from None
    elements, links = _check_xml(path, text)
    urdf = _load_yourdfpy(path)
    parent_joint = {j.child: j for j in urdf.robot.joints}
    children = {}
    for j in urdf.robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    roots = [name for name in links if name not in parent_joint]
    if base is None:
        if len(roots) != 1:
            raise RobotFileError(path, "--base", f"the URDF has {len(roots)} root links ({', '.join(roots)}); "
                                                 f"choose one with --base")
        base = roots[0]
    elif base not in links:
        raise RobotFileError(path, f"--base {base}", f"no such link; links: {', '.join(links)}")
    if flange is None:
        below, stack = [], [base]
        while stack:
            link = stack.pop()
            below += children.get(link, [])
            stack += children.get(link, [])
        leaves = [name for name in links if name in below and not children.get(name)]
        if len(leaves) != 1:
            raise RobotFileError(path, "--flange", f"{len(leaves)} leaf links below '{base}' "
                                                   f"({', '.join(leaves) or 'none'}); choose one with --flange")
        flange = leaves[0]
    elif flange not in links:
        raise RobotFileError(path, f"--flange {flange}", f"no such link; links: {', '.join(links)}")
    chain, link = [], flange
    while link != base:
        if link not in parent_joint:
            raise RobotFileError(path, f"--flange {flange}", f"link '{flange}' is not below the base link "
                                                             f"'{base}'")
        chain.append(parent_joint[link])
        link = parent_joint[link].parent
    if not chain:
        raise RobotFileError(path, f"--flange {flange}", "the flange is the base link: no joints between them")
    joints = []
    for j in reversed(chain):
        where = f"joint '{j.name}'"
        if j.type not in _MOVABLE + ("fixed",):
            raise RobotFileError(path, f"{where} type", f"a {j.type} joint cannot be calibrated as a serial "
                                                        f"chain (revolute, continuous, prismatic, fixed)")
        if j.mimic is not None and j.type in _MOVABLE:
            raise RobotFileError(path, f"{where} <mimic joint='{j.mimic.joint}'>",
                                 "mimic joints are not supported: a coupled joint is no independent axis "
                                 "of the chain")
        limits = None
        limit_element = elements[j.name].find("limit")
        lo = None if limit_element is None else limit_element.get("lower")
        hi = None if limit_element is None else limit_element.get("upper")
        if j.type in ("revolute", "prismatic") and (lo is None or hi is None):
            raise RobotFileError(path, f"{where} <limit>", "a revolute or prismatic joint needs lower and "
                                                           "upper limits")
        if j.type in _MOVABLE and lo is not None and hi is not None:
            limits = (float(lo), float(hi))
            if limits[0] >= limits[1]:
                raise RobotFileError(path, f"{where} <limit>", f"lower {lo} is not below upper {hi}")
        origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        if j.type in _MOVABLE:
            axis = axis / np.linalg.norm(axis)
        joints.append(UrdfJoint(j.name, j.type, j.parent, j.child, origin, axis, limits))
    if not any(j.type in _MOVABLE for j in joints):
        raise RobotFileError(path, f"--flange {flange}", f"no revolute, continuous or prismatic joint between "
                                                         f"'{base}' and '{flange}'")
    return UrdfChain(str(path), urdf.robot.name or path.stem, base, flange, tuple(joints))


def _clean(value):
    """A float without conversion noise (``0.10915 * 1000 = 109.14999999999999`` -> 109.15)."""
    return float(f"{value:.15g}")


def origin_elements(origin, source):
    """Elements of an ``<origin>``: ``Tx Ty Tz`` [mm] then ``Rz Ry Rx`` [deg], zeros left out.

    origin : array, shape (4, 4), [m]
    """
    elements = []
    for axis, v in enumerate(origin[:3, 3]):
        if v != 0.0:
            elements.append({"T": f"T{_AXES[axis]}", "value": _clean(v * MM_PER_M), "source": source})
    roll, pitch, yaw = rpy_from_rotation(origin[:3, :3])
    for transform, angle in (("Rz", yaw), ("Ry", pitch), ("Rx", roll)):
        if abs(angle) > 1e-15:
            elements.append({"T": transform, "value": _clean(math.degrees(angle)), "source": source})
    return elements


def axis_alignment(axis):
    r"""The coordinate axis nearest to ``axis`` and the rotations that carry it there.

    .. math:: A = R_i(\alpha)\,R_j(\beta), \quad A\,e_k = s\,a, \quad
              \beta = \arcsin(s a_i), \quad \alpha = \operatorname{atan2}(-s a_j, s a_k)

    with (i, j, k) cyclic and s the sign of :math:`a_k`.

    Parameters
    ----------
    axis : array, shape (3,)
        Unit joint axis.

    Returns
    -------
    k : int
        0, 1, 2 for x, y, z.
    sign : float
        +1 or -1.
    rotations : list of (str, float)
        ``[(R_i, alpha), (R_j, beta)]`` [deg], zero angles left out.
    """
    a = np.asarray(axis, dtype=float)
    k = int(np.argmax(np.abs(a)))
    sign = 1.0 if a[k] > 0 else -1.0
    i, j = (k + 1) % 3, (k + 2) % 3
    beta = math.asin(max(-1.0, min(1.0, sign * a[i])))
    alpha = math.atan2(-sign * a[j], sign * a[k])
    rotations = [(f"R{_AXES[i]}", math.degrees(alpha)), (f"R{_AXES[j]}", math.degrees(beta))]
    return k, sign, [(t, v) for t, v in rotations if v != 0.0]


def joint_elements(joint, number):
    """Elements of a movable joint's motion: alignment, the joint element, alignment undone.

    Revolute limits [rad] become deg, prismatic ones [m] mm; a continuous joint
    without limits gets [-180, 180] deg.
    """
    k, sign, rotations = axis_alignment(joint.axis)
    kind = "T" if joint.type == "prismatic" else "R"
    scale = MM_PER_M if kind == "T" else 180.0 / math.pi
    limits = [-180.0, 180.0] if joint.limits is None else [_clean(v * scale) for v in joint.limits]
    element = {"T": f"{kind}{_AXES[k]}", "joint": number, "limits": limits, "source": joint.name}
    if sign < 0:
        element["direction"] = -1
    before = [{"T": t, "value": v, "source": joint.name} for t, v in rotations]
    after = [{"T": t, "value": -v, "source": joint.name} for t, v in reversed(rotations)]
    return before + [element] + after


def urdf_chain_elements(chain):
    """The robot-file chain (list of element tables) of a :class:`UrdfChain`, base to flange."""
    elements, number = [], 0
    for joint in chain.joints:
        elements += origin_elements(joint.origin, joint.name)
        if joint.type in _MOVABLE:
            number += 1
            elements += joint_elements(joint, number)
    return elements
