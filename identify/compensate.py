r"""Off-line compensation (paper Section 2, Step 5): corrected joint targets.

For a joint target q of the nominal program, the corrected joints q' make the
identified robot put the measurement tool where the nominal robot would:

.. math::
    R_F^{id}(q')\,R_u = R_F^{nom}(q), \qquad
    o_F^{id}(q') + R_F^{id}(q')\,c^{id} = o_F^{nom}(q) + R_F^{nom}(q)\,c

with :math:`(R_u, t_u)` the rigid motion carrying the nominal reference points
to their estimates (Kabsch) and :math:`c^{id} = t_u + R_u c` the TCP moved with
them (SPEC, The TCP). Solved by Newton's method on the 6-D pose error with the
flange Jacobian. With ``position_only`` the TCP alone is matched, with the
smallest joint change:

.. math:: \min_{q'} \|q' - q\|^2 \quad\text{s.t.}\quad p_{TCP}^{id}(q') = p_{TCP}^{nom}(q)

(Gauss-Newton projections: :math:`q_{k+1} = q + J^+\,(e_k + J\,(q_k - q))`).

Cartesian targets (:func:`compensate_poses`) give the goal pose of a tool
frame directly: :math:`(R_g, p_g)`, reached from the nominal robot's solution
:math:`q^{nom}` (the branch, see :mod:`model.inverse_kinematics`). The tool frame of
the measurement tool is F moved to the TCP, carried with the reference points:
:math:`(I, c)` on the nominal robot and :math:`(R_u, c^{id})` on the identified one; a
production tool frame (``--tool-frame``, ``--tcp``) is the same frame in F on both.

The predicted remaining TCP error at q' is
:math:`\sqrt{\mathrm{trace}(J_0\,C\,J_0^T)}` with :math:`J_0 = \partial p_{TCP}(q')/\partial x`
over the unknowns and C their covariance from the identification.
"""

import weakref
from dataclasses import dataclass, fields, replace

import numpy as np

from model.errors import DataFileError, UserError
from model.inverse_kinematics import IKOptions, ToolFrame, solve_pose, task_jacobian, wrap_into_limits
from model.tool import rigid_fit
from model.unknowns import POINT_SUFFIXES, STATION_SUFFIXES, Unknowns, test_pose_jacobian

__all__ = ["CalibratedModel", "CompensationOptions", "CompensationResult", "TargetError", "model_from_result",
           "compensate", "compensate_poses", "predicted_tcp_error", "generic_rank", "OK"]

#: The ``status`` of a target that was corrected.
OK = "ok"


class TargetError(UserError):
    """A target that cannot be corrected (out of limits, singular, unreachable).

    ``row`` is the 0-based index of the target among those given.
    """

    def __init__(self, row, message):
        self.row = row
        self.message = message
        super().__init__(f"target {row + 1}: {message}")


@dataclass(frozen=True, eq=False)
class CalibratedModel:
    """The nominal robot with what an identification (or a truth) says about it.

    Attributes
    ----------
    nominal : Robot
    deviations : array, shape (n_params,), [mm or deg]
    tool_points : array, shape (n_points, 3), [mm]
        Estimated reference points in F.
    unknowns : Unknowns or None
        Layout of ``covariance``.
    covariance : array, shape (n_x, n_x), [mm, deg] or None
    """

    nominal: object
    deviations: np.ndarray
    tool_points: np.ndarray
    unknowns: Unknowns | None = None
    covariance: np.ndarray | None = None

    @property
    def tool_motion(self):
        """(R_u (3, 3), t_u (3,) [mm]): rigid motion from the nominal to the estimated points, in F."""
        return rigid_fit(self.nominal.tool_points, self.tool_points)

    @property
    def tcp(self):
        """The TCP moved with the estimated points [mm, in F]."""
        R_u, t_u = self.tool_motion
        return t_u + R_u @ self.nominal.tcp

    def identified_robot(self):
        """Nominal plus deviations, estimated tool points, moved TCP."""
        return self.nominal.calibrated(self.deviations, self.tool_points)

    def tool_frames(self, production=None):
        """(nominal, identified) :class:`~model.inverse_kinematics.ToolFrame` in F.

        Without ``production``: F moved to the TCP, axes parallel to F, on the nominal
        robot, and that frame carried with the estimated reference points (rotation
        :math:`R_u`, origin the moved TCP) on the identified one. A production tool frame
        (not moved by the reference points) is the same on both.
        """
        if production is not None:
            return production, production
        R_u, t_u = self.tool_motion
        return ToolFrame.at(self.nominal.tcp), ToolFrame(R_u, t_u + R_u @ self.nominal.tcp)


@dataclass(frozen=True, eq=False)
class CompensationResult:
    """Corrected joints of each target.

    Attributes
    ----------
    q : array, shape (K, n_joints), [deg or mm]
        Corrected joint values.
    targets : array, shape (K, n_joints), [deg or mm]
    tcp_error : array, shape (K,), [mm]
        Distance of the identified robot's TCP at ``q`` from the nominal TCP target
        (a convergence check, ~1e-9 mm).
    orientation_error : array, shape (K,), [deg]
        Angle between the identified tool orientation at ``q`` and the target
        (not matched with ``position_only``).
    iterations : array of int, shape (K,)
    status : list of str, length K
        ``"ok"`` or why the target could not be corrected (then its ``q`` is not usable).
    """

    q: np.ndarray
    targets: np.ndarray
    tcp_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray
    status: list | None = None

    @property
    def ok(self):
        """array of bool, shape (K,): the target was corrected."""
        return np.array([s == OK for s in self.status], dtype=bool)

    @property
    def dq_max(self):
        """Largest joint change against the nominal joints, per target: array (K,), [deg or mm]."""
        return np.max(np.abs(self.q - self.targets), axis=1)


def _document_key(document, key, path):
    if key not in document:
        raise DataFileError(path, f"missing key {key!r}: not an identification result (result.json)")
    return document[key]


def _number(value, key, path):
    """``value`` as a float when it is a finite JSON number, else a DataFileError naming ``key``."""
    if not isinstance(value, bool) and isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            number = np.inf
        if np.isfinite(number):
            return number
    raise DataFileError(path, f"{key}: expected a finite number, got {_short(value)}")


def _short(value, width=40):
    """``repr(value)`` cut to ``width`` characters, for one-line messages."""
    text = repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def _list(value, key, path, what):
    if not isinstance(value, list):
        raise DataFileError(path, f"{key}: expected a list of {what}, got {type(value).__name__}")
    return value


def _entry(item, key, path, fields):
    if not isinstance(item, dict):
        raise DataFileError(path, f"{key}: expected an object with {', '.join(fields)}, got {_short(item)}")
    for field in fields:
        if field not in item:
            raise DataFileError(path, f"{key}: missing key {field!r}")
    return item


def _close(a, b, rtol, *scales):
    """|a - b| <= rtol * max(1, |scales|...) (a relative comparison that tolerates zero)."""
    return abs(a - b) <= rtol * max([1.0] + [abs(v) for v in scales])


def _parameters(robot, parameters, path, rtol):
    """Deviations [mm or deg] in model order from result.json's ``parameters`` (every one, once)."""
    deviations = np.full(len(robot.parameter_names), np.nan)
    fixed = {}
    for i, item in enumerate(_list(parameters, "parameters", path, "{name, nominal, estimate, deviation, ...}")):
        _entry(item, f"parameters[{i}]", path, ("name",))
        name = item["name"]
        if not isinstance(name, str) or name not in robot.parameter_names:
            raise DataFileError(path, f"parameters[{i}].name: {_short(name)} is not a parameter of robot {robot.name} "
                                      f"({', '.join(robot.parameter_names)})")
        k = robot.parameter_index(name)
        if np.isfinite(deviations[k]):
            raise DataFileError(path, f"parameters: {name} is listed twice")
        key = f"parameters: {name}"
        _entry(item, key, path, ("nominal", "estimate", "deviation"))
        nominal = _number(item["nominal"], f"{key}: nominal", path)
        estimate = _number(item["estimate"], f"{key}: estimate", path)
        deviation = _number(item["deviation"], f"{key}: deviation", path)
        if not _close(nominal, robot.nominal[k], rtol, robot.nominal[k]):
            raise DataFileError(path, f"{key}: nominal {nominal!r} differs from the robot document's "
                                      f"{float(robot.nominal[k])!r}")
        if not _close(deviation, estimate - nominal, rtol, nominal, estimate):
            raise DataFileError(path, f"{key}: deviation {deviation!r} is not estimate - nominal = "
                                      f"{estimate - nominal!r}")
        deviations[k] = deviation
        if "fixed" in item:
            if not isinstance(item["fixed"], bool):
                raise DataFileError(path, f"{key}: fixed: expected true or false, got {_short(item['fixed'])}")
            fixed[name] = item["fixed"]
    missing = [n for n, d in zip(robot.parameter_names, deviations) if not np.isfinite(d)]
    if missing:
        raise DataFileError(path, f"parameters: missing {', '.join(missing)}; every parameter of robot "
                                  f"{robot.name} must be listed once")
    return deviations, fixed


def _tool_points(robot, tool_points, path):
    """Estimated reference points (n_points, 3) [mm in F] from ``tool_points`` (every point, once)."""
    points = np.full((robot.n_points, 3), np.nan)
    known = {}
    for i, item in enumerate(_list(tool_points, "tool_points", path, "{point, estimate: [x, y, z]}")):
        _entry(item, f"tool_points[{i}]", path, ("point", "estimate"))
        j = item["point"]
        if isinstance(j, bool) or not isinstance(j, int) or not 1 <= j <= robot.n_points:
            raise DataFileError(path, f"tool_points[{i}].point: {_short(j)} is not a reference point of robot "
                                      f"{robot.name} (1..{robot.n_points})")
        if np.all(np.isfinite(points[j - 1])):
            raise DataFileError(path, f"tool_points: point {j} is listed twice")
        xyz = item["estimate"]
        if not isinstance(xyz, list) or len(xyz) != 3:
            raise DataFileError(path, f"tool_points: point {j}: estimate: expected [x, y, z] in mm, "
                                      f"got {_short(xyz)}")
        points[j - 1] = [_number(v, f"tool_points: point {j}: estimate", path) for v in xyz]
        if "known" in item:
            known[j] = item["known"]
    missing = [str(j) for j in range(1, robot.n_points + 1) if not np.all(np.isfinite(points[j - 1]))]
    if missing:
        raise DataFileError(path, f"tool_points: missing point(s) {', '.join(missing)}; robot {robot.name} has "
                                  f"{robot.n_points} reference point(s), each listed once")
    return points, known


def _station_flags(document, path):
    """{station id: known} from ``stations`` (ids only when ``known`` is absent); None without stations."""
    if "stations" not in document:
        return None
    out = {}
    for i, item in enumerate(_list(document["stations"], "stations", path, "{id, translation, rotation, ...}")):
        _entry(item, f"stations[{i}]", path, ("id",))
        if not isinstance(item["id"], str) or item["id"] in out:
            raise DataFileError(path, f"stations[{i}].id: {_short(item['id'])} is not a new station id")
        out[item["id"]] = item.get("known")
    return out


def model_from_result(document, path="result.json", *, rtol=1e-9, symmetry_rtol=1e-9):
    """A :class:`CalibratedModel` from a result.json (or truth.json) document, checked strictly.

    Uses ``robot`` (the nominal robot document), ``parameters`` (deviations),
    ``tool_points`` (estimates) and ``covariance`` (``names``, ``matrix``) when present.

    Parameters
    ----------
    document : dict
        The parsed JSON.
    path : str
        The file name, for messages.
    rtol : float
        Relative tolerance (to ``max(1, |values|)``) of ``deviation = estimate - nominal``
        and of ``nominal`` against the robot document.
    symmetry_rtol : float
        Largest asymmetry of the covariance matrix, relative to its largest entry.

    Raises
    ------
    DataFileError
        A one-line message naming ``path`` and the key: ``schema_version`` other
        than 1; a parameter missing, listed twice, unknown, not a finite number,
        or whose ``deviation`` is not ``estimate - nominal``; a tool point missing
        or listed twice; covariance names that are not the unknowns the document
        describes (fixed parameters, known stations and points excluded), or a
        matrix that is not finite, square and symmetric.
    """
    from model.robot_file import robot_from_dict

    if not isinstance(document, dict):
        raise DataFileError(path, "expected a JSON object (result.json)")
    version = _document_key(document, "schema_version", path)
    if isinstance(version, bool) or version != 1:
        raise DataFileError(path, f"schema_version: expected 1, got {_short(version)}")
    robot = robot_from_dict(_document_key(document, "robot", path), source=f"{path}: robot")
    deviations, fixed = _parameters(robot, _document_key(document, "parameters", path), path, rtol)
    tool_points, point_known = _tool_points(robot, _document_key(document, "tool_points", path), path)
    stations = _station_flags(document, path)
    unknowns = covariance = None
    if "covariance" in document:
        block = _entry(document["covariance"], "covariance", path, ("names", "matrix"))
        names = _list(block["names"], "covariance: names", path, "unknown names")
        for n in names:
            if not isinstance(n, str):
                raise DataFileError(path, f"covariance: names: {_short(n)} is not an unknown name")
        if len(set(names)) != len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise DataFileError(path, f"covariance: names: {twice} is listed twice")
        unknowns = _unknowns_from_names(robot, tuple(names), path)
        _check_covariance_names(unknowns, fixed, stations, point_known, path)
        matrix = _list(block["matrix"], "covariance: matrix", path, "rows")
        n = len(names)
        if len(matrix) != n or any(not isinstance(row, list) or len(row) != n for row in matrix):
            raise DataFileError(path, f"covariance: matrix: expected {n} rows of {n} numbers (one per name)")
        covariance = np.array([[_number(v, "covariance: matrix", path) for v in row] for row in matrix])
        if covariance.size:
            asym = np.max(np.abs(covariance - covariance.T))
            if asym > symmetry_rtol * np.max(np.abs(covariance)):
                raise DataFileError(path, f"covariance: matrix is not symmetric (asymmetry {asym:.3g})")
    return CalibratedModel(robot, deviations, tool_points, unknowns, covariance)


def _check_covariance_names(unknowns, fixed, stations, point_known, path):
    """The covariance's unknowns agree with what ``parameters``, ``stations`` and ``tool_points`` say."""
    in_cov = set(unknowns.parameter_names)
    for name, is_fixed in fixed.items():
        if is_fixed == (name in in_cov):
            raise DataFileError(path, f"covariance: names: {name} is {'fixed' if is_fixed else 'not fixed'} in "
                                      f"parameters but {'listed' if is_fixed else 'not listed'} in the covariance")
    if stations is not None:
        for sid in unknowns.station_ids:
            if sid not in stations:
                raise DataFileError(path, f"covariance: names: station {sid} is not in stations "
                                          f"({', '.join(stations) or 'none'})")
        for sid, known in stations.items():
            if known is False and sid not in unknowns.station_ids:
                raise DataFileError(path, f"covariance: names: station {sid} is estimated (stations) but has "
                                          "no entries in the covariance")
            if known is True and sid in unknowns.station_ids:
                raise DataFileError(path, f"covariance: names: station {sid} is known (stations) but listed "
                                          "in the covariance")
    for j, known in point_known.items():
        if known is False and j not in unknowns.point_indices:
            raise DataFileError(path, f"covariance: names: tool point {j} is estimated (tool_points) but has "
                                      "no entries in the covariance")
        if known is True and j in unknowns.point_indices:
            raise DataFileError(path, f"covariance: names: tool point {j} is known (tool_points) but listed "
                                      "in the covariance")


def _unknowns_from_names(robot, names, path):
    parameters = tuple(n for n in names if "." not in n)
    stations, points = [], []
    for n in names:
        if "." not in n:
            continue
        head, suffix = n.rsplit(".", 1)
        if suffix in STATION_SUFFIXES and head not in stations:
            stations.append(head)
        elif suffix in POINT_SUFFIXES and head.startswith("t") and head[1:].isdigit():
            j = int(head[1:])
            if j not in points:
                points.append(j)
        elif suffix not in STATION_SUFFIXES:
            raise DataFileError(path, f"covariance: names: {n!r} is not an unknown name "
                                      "(a parameter, S.tx ... S.rz or tJ.x tJ.y tJ.z)")
    for n in parameters:
        if n not in robot.parameter_names:
            raise DataFileError(path, f"covariance: names: {n!r} is not a parameter of robot {robot.name}")
    order = [robot.parameter_index(n) for n in parameters]
    if order != sorted(order):
        raise DataFileError(path, "covariance: names: parameters are not in model order")
    for j in points:
        if not 1 <= j <= robot.n_points:
            raise DataFileError(path, f"covariance: names: t{j} is not a reference point of robot {robot.name}")
    unknowns = Unknowns(parameters, tuple(stations), tuple(points))
    if unknowns.names != tuple(names):
        raise DataFileError(path, "covariance: names are not the unknowns in x order (parameters in model "
                                  "order, then per station S.tx S.ty S.tz S.rx S.ry S.rz, then per tool point "
                                  "tJ.x tJ.y tJ.z)")
    return unknowns


_GENERIC_RANK = weakref.WeakKeyDictionary()


def generic_rank(robot, position_only, *, n_configs=8, seed=0, rtol=1e-8):
    """Rank of the task Jacobian at random configurations (6-D pose or TCP position).

    Cached per robot object (the robot is immutable).
    """
    from model.identifiability import random_configurations

    key = (bool(position_only), n_configs, seed, rtol)
    cached = _GENERIC_RANK.setdefault(robot, {})
    if key not in cached:
        q = random_configurations(robot, n_configs, np.random.default_rng(seed))
        A = task_jacobian(robot, q, robot.tcp, position_only, orientation_length=1000.0)
        s = np.linalg.svd(A, compute_uv=False)
        cached[key] = int(np.max(np.sum(s > rtol * s[:, :1], axis=1)))
    return cached[key]


@dataclass(frozen=True)
class CompensationOptions:
    """Settings of :func:`compensate` and :func:`compensate_poses` (``compensate`` flags).

    Attributes
    ----------
    position_only : bool
        Match the TCP alone, with the smallest joint change.
    production_tool : ToolFrame or None
        A production tool frame in F (``--tool-frame``, ``--tcp``) instead of the
        measurement tool's frame.
    keep_going : bool
        Mark targets that cannot be corrected in ``status`` instead of raising.
    max_iterations : int
    position_tolerance : float, [mm]
        TCP error at which the iteration stops.
    orientation_tolerance : float, [rad]
        Orientation error at which the iteration stops (full pose).
    singular_tolerance : float
        A target is near singular when the smallest of the generic-rank singular
        values of the task Jacobian (orientation rows times ``orientation_length``)
        is below this fraction of the largest, at the target or at the correction.
    orientation_length : float, [mm]
        Length that makes orientation rows comparable with position rows.
    check_limits : bool
        Refuse a target or a correction outside the joint limits.
    check_singular : bool
        Refuse a target or a correction near a singularity.
    """

    position_only: bool = False
    production_tool: ToolFrame | None = None
    keep_going: bool = False
    max_iterations: int = 50
    position_tolerance: float = 1e-9
    orientation_tolerance: float = 1e-11
    singular_tolerance: float = 1e-3
    orientation_length: float = 1000.0
    check_limits: bool = True
    check_singular: bool = True


def _options(options, overrides):
    o = CompensationOptions() if options is None else options
    unknown = set(overrides) - {f.name for f in fields(CompensationOptions)}
    if unknown:
        raise TypeError(f"unknown compensation option(s): {', '.join(sorted(unknown))}")
    return replace(o, **overrides) if overrides else o


def compensate(model, q, options=None, **overrides):
    r"""Corrected joints of each nominal joint target ``q`` (see the module docstring).

    Parameters
    ----------
    model : CalibratedModel
    q : array, shape (K, n_joints), [deg or mm]
        Joint targets of the nominal program.
    options : CompensationOptions, optional
    **overrides
        Fields of :class:`CompensationOptions` changed on top of ``options``
        (``compensate(model, q, position_only=True)``).

    Returns
    -------
    CompensationResult

    Raises
    ------
    TargetError
        Naming the first target that cannot be corrected (out of limits, near a
        singularity, or unreachable: no convergence; e.g. a full pose for a robot with
        fewer than 6 joints), unless ``keep_going``.
    """
    o = _options(options, overrides)
    q = model.nominal.check_joints(q)
    tool_nominal, _ = model.tool_frames(o.production_tool)
    R_F, o_F = model.nominal.flange_pose(q)
    return compensate_poses(model, R_F @ tool_nominal.rotation, o_F + R_F @ tool_nominal.origin, q, o)


def compensate_poses(model, goal_R, goal_p, q_nominal, options=None, *, status=None, **overrides):
    r"""Joints with which the identified robot puts the tool frame at the goal poses.

    .. math:: R^{id}(q') = R_g, \qquad p^{id}(q') = p_g

    Newton from the nominal solution ``q_nominal`` (with ``position_only``: the
    solution nearest it).

    Parameters
    ----------
    model : CalibratedModel
    goal_R : array, shape (K, 3, 3)
        Goal orientation of the tool frame in the robot base frame.
    goal_p : array, shape (K, 3), [mm]
        Goal TCP in the robot base frame.
    q_nominal : array, shape (K, n_joints), [deg or mm]
        The nominal robot's joints at the goals (for joint targets: the targets).
    options : CompensationOptions, optional
    status : list of str, optional
        Targets already known not to be correctable (not ``"ok"``) are skipped.
    **overrides
        Fields of :class:`CompensationOptions` changed on top of ``options``.

    Returns
    -------
    CompensationResult
    """
    o = _options(options, overrides)
    nominal = model.nominal
    identified = model.identified_robot()
    q = nominal.check_joints(q_nominal)
    K, n = q.shape
    status = [OK] * K if status is None else list(status)
    _, tool = model.tool_frames(o.production_tool)
    position_only, keep_going = o.position_only, o.keep_going
    rank = generic_rank(nominal, position_only)

    marked = []   # rows this call refuses; without keep_going the first in program order is the error

    def mark(rows, messages):
        for k, message in zip(rows, messages):
            if status[k] == OK:
                status[k] = message
                marked.append(int(k))

    def refuse_first():
        if marked and not keep_going:
            k = min(marked)
            raise TargetError(k, status[k])

    if o.check_limits:
        outside = np.flatnonzero(~nominal.within_limits(q))
        mark(outside, [_limits_message(nominal, q[k], "target") for k in outside])
    if o.check_singular:
        _check_singular(nominal, q, tool.origin, position_only, rank, o.singular_tolerance, o.orientation_length,
                        "target", mark)
    qc = q.copy()
    err_p = np.zeros(K)
    err_r = np.zeros(K)
    iterations = np.zeros(K, dtype=int)
    rows = np.flatnonzero([s == OK for s in status])
    if rows.size:
        options = IKOptions(max_iterations=o.max_iterations, position_tolerance=o.position_tolerance,
                            orientation_tolerance=o.orientation_tolerance, orientation_length=o.orientation_length)
        sol = solve_pose(identified, tool, np.asarray(goal_R)[rows], np.asarray(goal_p)[rows], q[rows],
                         position_only=position_only, anchor=q[rows] if position_only else None, options=options)
        qc[rows], err_p[rows], err_r[rows], iterations[rows] = (
            sol.q, sol.position_error, np.radians(sol.orientation_error), sol.iterations)
        what = "TCP" if position_only else "tool pose"
        hint = "" if position_only or n >= 6 else \
            f" (a robot with {n} joints cannot match a full pose; use --position-only)"
        failed = rows[~sol.converged]
        if failed.size and not hint:
            # Newton wandering off from a nearly singular start: say so.
            A = task_jacobian(nominal, q[failed], tool.origin, position_only, o.orientation_length)
            s = np.linalg.svd(A, compute_uv=False)
            ratio = s[:, rank - 1] / s[:, 0]
        mark(failed, [f"the identified robot cannot reach the {what} (error {err_p[k]:.3g} mm, "
                      f"{np.degrees(err_r[k]):.3g} deg after {o.max_iterations} iterations){hint}"
                      + (f"; the target is close to a singularity (singular value ratio {ratio[i]:.2g})"
                         if not hint and ratio[i] < 10 * o.singular_tolerance else "")
                      for i, k in enumerate(failed)])
    qc = wrap_into_limits(nominal, qc)
    if o.check_limits:
        outside = np.flatnonzero(~nominal.within_limits(qc))
        mark(outside, [_limits_message(nominal, qc[k], "corrected joints") for k in outside])
    if o.check_singular:
        _check_singular(identified, qc, tool.origin, position_only, rank, o.singular_tolerance,
                        o.orientation_length, "corrected joints", mark)
    refuse_first()
    return CompensationResult(qc, q, err_p, np.degrees(err_r), iterations, status)


def _limits_message(robot, qk, what):
    lim = robot.joint_limits
    for j, (v, (lo, hi)) in enumerate(zip(qk, lim)):
        if v < lo - 1e-9 or v > hi + 1e-9:
            return f"{what} q{j + 1} = {v:.6f} outside the joint limits [{lo:g}, {hi:g}]"
    return f"{what} outside the joint limits"


def _check_singular(robot, q, tool_origin, position_only, rank, tolerance, orientation_length, what, mark):
    A = task_jacobian(robot, q, tool_origin, position_only, orientation_length)
    s = np.linalg.svd(A, compute_uv=False)
    ratio = s[:, rank - 1] / s[:, 0]
    near = np.flatnonzero(ratio < tolerance)
    mark(near, [f"{what} near a singularity (singular value ratio {ratio[k]:.2g} < {tolerance:g}); "
                "move the target away from it" for k in near])


def predicted_tcp_error(model, q, tcp=None):
    r"""Predicted RMS TCP error left at ``q``: :math:`\sqrt{\mathrm{trace}(J_0 C J_0^T)}` [mm].

    Parameters
    ----------
    model : CalibratedModel (with ``covariance``)
    q : array, shape (K, n_joints), [deg or mm]
    tcp : array, shape (3,), [mm in F], optional
        A production TCP fixed in F (``--tcp``, ``--tool-frame``): only the robot
        parameters move it. Default the measurement tool's TCP, moved with the points.

    Returns
    -------
    array, shape (K,), [mm]
    """
    if model.covariance is None:
        raise UserError("the identification result has no covariance: cannot predict the remaining error")
    if tcp is None:
        J0 = test_pose_jacobian(model.nominal, q, model.unknowns, deviations=model.deviations,
                                tool_points=model.tool_points)
    else:
        robot, unknowns = model.nominal, model.unknowns
        q = robot.check_joints(q)
        J0 = np.zeros((q.shape[0], 3, unknowns.size))
        if unknowns.n_parameters:
            J = robot.parameter_jacobian(q, model.deviations, points=np.asarray(tcp, float)[None, :])[:, 0]
            cols = [robot.parameter_index(name) for name in unknowns.parameter_names]
            J0[:, :, unknowns.parameter_slice] = J[..., cols]
    var = np.einsum("kia,ab,kib->k", J0, model.covariance, J0)
    return np.sqrt(np.clip(var, 0.0, None))
