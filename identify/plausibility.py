r"""Plausibility of a calibration: is this what a manufactured robot of this model looks like?

A data set with a mistake in it (coordinates in cm, a joint direction
flipped, point labels swapped, joint columns in the wrong order, a tracker
moved without a station column, mirrored axes) is often fitted "well" by a
wildly wrong geometry. Four checks catch it:

1. **Length scale** of the data against the model, before any fit:

   .. math:: s = \frac{\sum_c \sum_{j<k} \|y_{cj} - y_{ck}\|}{\sum_c \sum_{j<k} \|u_j - u_k\|}

   the distances between the reference points measured in one
   configuration against the nominal tool's (independent of stations, joints
   and point labels). With one reference point, the spread of the measured
   points about their centroid against the nominal robot's. Any factor
   further than ``SCALE_TOLERANCE`` from 1 is named, with the unit it
   suggests (m: 0.001, cm: 0.1, in: 1/25.4).
2. **Convergence** of the fit.
3. **Deviations** against the robot file's ``plausible`` limits (defaults
   :data:`DEFAULT_LIMITS`): lengths (``length_mm``), angles (``angle_deg``),
   joint zero offsets (``joint_offset_deg``; 1-2 deg occur on real robots),
   a breach being a 95 % interval that lies wholly beyond the limit;
   the estimated tool points, once their best rigid motion is removed, must
   keep the nominal tool's shape within ``length_mm``.
4. **Fit**: a sigma above ``length_mm`` is no robot of this model.

A breach is an :class:`ImplausibleError` (exit 2, nothing written) naming
the likely causes, unless the caller accepts implausible results; then the
result carries a :class:`Plausibility` with ``plausible = False``.
"""

from dataclasses import dataclass, field

import numpy as np

from model.errors import UserError

__all__ = ["DEFAULT_LIMITS", "SCALE_TOLERANCE", "LENGTH_UNITS_MM", "PlausibilityLimits", "Plausibility",
           "ImplausibleError", "data_length_scale", "scale_problem", "assess_fit", "tracker_noise_warning",
           "result_refusal"]

#: robot-file ``plausible`` defaults: largest deviations of a manufactured robot.
DEFAULT_LIMITS = {"length_mm": 10.0, "angle_deg": 2.0, "joint_offset_deg": 5.0}
#: relative distance from 1 beyond which the data's length scale is not the model's.
SCALE_TOLERANCE = 0.05
#: millimetres per unit of the ``--length-unit`` choices.
LENGTH_UNITS_MM = {"mm": 1.0, "m": 1000.0, "cm": 10.0, "in": 25.4}
_UNIT_NAMES = {"m": "metres", "cm": "centimetres", "in": "inches"}
#: a typical laser tracker's noise [mm], against which a fit's sigma is judged without --tracker-noise.
TRACKER_SIGMA_MM = 0.01

_CAUSES = {
    "units": "coordinates in another length unit (--length-unit)",
    "robot": "a robot file that is not this robot's",
    "direction": "a joint whose direction is the opposite of the robot file's (direction = -1)",
    "columns": "joint columns in the wrong order or in radians",
    "labels": "swapped point labels",
    "tracker": "a tracker moved without a station column",
    "mirror": "swapped or mirrored coordinate axes (x/y)",
}


class ImplausibleError(UserError):
    """A data set or a calibration that no manufactured robot of this model would give."""

    def __init__(self, message, plausibility=None):
        self.plausibility = plausibility
        super().__init__(message)


@dataclass(frozen=True)
class PlausibilityLimits:
    """Largest plausible deviations: ``length_mm`` [mm], ``angle_deg`` [deg], ``joint_offset_deg`` [deg]."""

    length_mm: float = DEFAULT_LIMITS["length_mm"]
    angle_deg: float = DEFAULT_LIMITS["angle_deg"]
    joint_offset_deg: float = DEFAULT_LIMITS["joint_offset_deg"]

    @classmethod
    def of(cls, robot):
        """The robot file's ``plausible`` table over the defaults."""
        return cls(**{**DEFAULT_LIMITS, **(robot.plausible or {})})

    def as_dict(self):
        return {"length_mm": self.length_mm, "angle_deg": self.angle_deg,
                "joint_offset_deg": self.joint_offset_deg}


@dataclass
class Plausibility:
    """Outcome of the checks: ``plausible``, the ``problems`` found (one phrase each), the likely
    ``causes`` (phrases), the data's ``length_scale`` and the ``limits`` applied."""

    plausible: bool
    problems: list = field(default_factory=list)
    causes: list = field(default_factory=list)
    length_scale: float = 1.0
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)

    def summary(self, max_problems=3):
        """One line: the problems (at most ``max_problems``) and the likely causes."""
        shown = "; ".join(self.problems[:max_problems])
        if len(self.problems) > max_problems:
            shown += f"; and {len(self.problems) - max_problems} more"
        causes = ", ".join(_CAUSES[c] for c in self.causes)
        return f"{shown}; likely causes: {causes}" if causes else shown

    def as_dict(self):
        return {"plausible": self.plausible, "problems": list(self.problems),
                "likely_causes": [_CAUSES[c] for c in self.causes], "length_scale": self.length_scale,
                "limits": self.limits.as_dict()}


def data_length_scale(measurements, robot):
    r"""Length scale of the data against the model (1 for data in mm of this robot).

    .. math:: s = \sum_c \sum_{j<k} \|y_{cj} - y_{ck}\| \Big/ \sum_c \sum_{j<k} \|u_j - u_k\|

    over the pairs of reference points measured in one configuration from one
    station (invariant to stations, joints and point labels); with no such
    pair, the RMS spread of each station's points about their centroid
    against the nominal robot's.

    Parameters
    ----------
    measurements : Measurements
    robot : Robot

    Returns
    -------
    float, or NaN when neither estimate exists (a single measured point)
    """
    m = measurements
    u = robot.tool_points
    n_points = u.shape[0]
    key = m.config * max(1, len(m.station_ids)) + m.station
    _, key = np.unique(key, return_inverse=True)
    row_of = np.full((int(key.max()) + 1, n_points), -1)
    row_of[key, m.point - 1] = np.arange(key.size)
    measured = nominal = 0.0
    for j in range(n_points):
        for k in range(j + 1, n_points):
            both = (row_of[:, j] >= 0) & (row_of[:, k] >= 0)
            if not np.any(both):
                continue
            d = m.xyz[row_of[both, j]] - m.xyz[row_of[both, k]]
            measured += float(np.sum(np.linalg.norm(d, axis=1)))
            nominal += float(np.count_nonzero(both) * np.linalg.norm(u[j] - u[k]))
    if nominal > 0:
        return measured / nominal
    p = robot.positions(m.q)[m.config, m.point - 1]
    spread_measured = spread_nominal = 0.0
    for s in range(len(m.station_ids)):
        rows = m.station == s
        if rows.sum() < 2:
            continue
        spread_measured += float(np.sum((m.xyz[rows] - m.xyz[rows].mean(axis=0)) ** 2))
        spread_nominal += float(np.sum((p[rows] - p[rows].mean(axis=0)) ** 2))
    return float(np.sqrt(spread_measured / spread_nominal)) if spread_nominal > 0 else float("nan")


def scale_problem(scale, tolerance=SCALE_TOLERANCE):
    """The problem phrase for a data length ``scale`` (None when within ``tolerance`` of 1); it names
    ``--length-unit U`` when the scale is within ``tolerance`` of 1 mm per unit U."""
    if not np.isfinite(scale) or abs(scale - 1.0) <= tolerance:
        return None
    for unit, mm in LENGTH_UNITS_MM.items():
        if unit != "mm" and abs(scale * mm - 1.0) <= tolerance:
            return (f"the measured lengths are {scale:.4g} times the robot model's: the coordinates look "
                    f"like {_UNIT_NAMES[unit]}, give --length-unit {unit}")
    return (f"the measured lengths are {scale:.4g} times the robot model's (distances between the "
            "reference points of one measurement): check the length unit and that the robot file "
            "describes this robot and tool")


def _parameter_kinds(robot):
    """name -> ``"length"``, ``"angle"`` or ``"joint_offset"`` for the chain's parameters."""
    kinds = {}
    for e in robot.chain:
        if e.param is None:
            continue
        if e.joint is not None:
            kinds[e.param] = "joint_offset" if e.kind == "R" else "length"
        else:
            kinds[e.param] = "length" if e.kind == "T" else "angle"
    return kinds


def _tool_misfit(nominal, estimated):
    """(largest distance [mm] of an estimated point from the nominal tool moved by their best rigid
    motion, angle [deg] of that motion's rotation)."""
    from model.tool import rigid_fit

    R, t = rigid_fit(nominal, estimated)
    shape = float(np.max(np.linalg.norm(estimated - (nominal @ R.T + t), axis=1)))
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
    return shape, angle


def _swapped_labels(nominal, estimated, length_mm, angle_deg):
    """A pair (j, k), 1-based, whose exchange brings the tool back to its shape and orientation."""
    n = nominal.shape[0]
    for j in range(n):
        for k in range(j + 1, n):
            swapped = estimated.copy()
            swapped[[j, k]] = estimated[[k, j]]
            shape, angle = _tool_misfit(nominal, swapped)
            if shape <= length_mm and angle <= angle_deg:
                return j + 1, k + 1
    return None


def assess_fit(robot, deviations, tool_points, *, converged, iterations, sigma, known, length_scale,
               half_widths=None, limits=None):
    """Checks 2-4 on an identification's outcome (check 1 on ``length_scale``).

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    deviations : mapping name -> float, [mm or deg]
    tool_points : array, shape (n_points, 3), [mm in F]
        Estimated reference points.
    converged : bool
    iterations : int
    sigma : float, [mm]
    known : tuple of str
        Groups held nominal (with ``"tool"`` the tool points are not judged).
    length_scale : float
        :func:`data_length_scale` of the data.
    half_widths : mapping name -> float, optional, [mm or deg]
        95 % half-widths of the deviations: a deviation breaches its limit only
        when its whole interval lies beyond it (noise alone never makes a fit
        implausible); missing names count as exact.
    limits : PlausibilityLimits, optional
        Default: the robot file's.

    Returns
    -------
    Plausibility
    """
    limits = PlausibilityLimits.of(robot) if limits is None else limits
    problems, causes = [], []

    def cause(*names):
        causes.extend(n for n in names if n not in causes)

    scale = scale_problem(length_scale)
    if scale:
        problems.append(scale)
        cause("units", "robot")
    if not converged:
        problems.append(f"the fit did not converge in {iterations} iterations (sigma {sigma:.4g} mm)")
        cause("tracker", "columns", "mirror", "robot")
    if np.isfinite(sigma) and sigma > limits.length_mm:
        problems.append(f"the fit leaves sigma {sigma:.4g} mm, above the {limits.length_mm:g} mm "
                        "plausible for this robot model")
        cause("tracker", "columns", "mirror", "robot")
    kinds = _parameter_kinds(robot)
    limit_of = {"length": (limits.length_mm, "mm", "length"), "angle": (limits.angle_deg, "deg", "angle"),
                "joint_offset": (limits.joint_offset_deg, "deg", "joint offset")}
    breaches = []
    half_widths = half_widths or {}
    for name, value in deviations.items():
        if name not in kinds:
            continue
        limit, unit, what = limit_of[kinds[name]]
        if not abs(value) - half_widths.get(name, 0.0) <= limit:
            breaches.append((abs(value) / limit, f"{name} deviates {value:+.4g} {unit} (plausible "
                                                 f"{what}: {limit:g} {unit})"))
            if unit == "deg" and abs(abs(value) - 180.0) < 10.0:
                cause("direction")
    if breaches:
        breaches.sort(key=lambda b: -b[0])
        problems.extend(text for _, text in breaches)
        cause("direction", "columns", "mirror", "robot")
    if "tool" not in known and robot.n_points >= 2:
        # The tool keeps its shape, and its orientation in F within a joint offset and an angle.
        nominal = robot.tool_points
        estimated = np.asarray(tool_points, dtype=float)
        shape, angle = _tool_misfit(nominal, estimated)
        turn = limits.joint_offset_deg + limits.angle_deg
        if not shape <= limits.length_mm:
            problems.append(f"the estimated tool points lie {shape:.3g} mm off the tool's shape (plausible: "
                            f"{limits.length_mm:g} mm)")
            cause("labels", "robot")
        elif not angle <= turn:
            text = (f"the estimated tool is turned {angle:.3g} deg in the flange frame (plausible: "
                    f"{turn:g} deg)")
            pair = _swapped_labels(nominal, estimated, limits.length_mm, turn) if not breaches else None
            if pair:
                text += f": points {pair[0]} and {pair[1]} look swapped"
            problems.append(text)
            cause("labels", "robot")
    return Plausibility(plausible=not problems, problems=problems, causes=causes,
                        length_scale=float(length_scale), limits=limits)


def tracker_noise_warning(sigma, chi2_dof, tracker_noise, ratio=8.0):
    """The warning for a fit far noisier than the tracker (None when it is not).

    Without a tracker noise model, ``sigma`` [mm] above ``ratio`` times
    :data:`TRACKER_SIGMA_MM`; with one, ``chi2_dof`` above ``ratio**2``.
    Heavy robots fit at 0.1-0.2 mm with a 0.01 mm tracker: not an error, a
    sign of non-geometric errors (compliance, gear errors).
    """
    if tracker_noise is None:
        if not sigma > ratio * TRACKER_SIGMA_MM:
            return None
        against = f"{sigma / TRACKER_SIGMA_MM:.3g} times a typical tracker's {TRACKER_SIGMA_MM:g} mm"
    else:
        if not chi2_dof > ratio**2:
            return None
        against = f"chi2/dof {chi2_dof:.3g} under the --tracker-noise model"
    return (f"sigma {sigma:.4g} mm is {against}: the geometric model may miss non-geometric errors "
            "(joint compliance, gear errors); compare models with python -m identify compare")


def result_refusal(document, robot, deviations, tool_points):
    """Why a result.json must not be used to compensate (None when it may).

    A fit that did not converge, one marked ``plausible: false`` (kept with
    ``--accept-implausible``), or one whose deviations, tool points or sigma
    fail :func:`assess_fit` now (a result.json written before these checks,
    or edited) is refused: compensating with it would move the robot by the
    absurd geometry (joints like q1 = -6382 deg).

    Parameters
    ----------
    document : dict
        The parsed result.json.
    robot : Robot
        Its nominal robot.
    deviations : array, shape (n_params,), [mm or deg]
    tool_points : array, shape (n_points, 3), [mm in F]

    Returns
    -------
    str or None
    """
    if document.get("converged") is False:
        return ("the identification did not converge (converged: false); its estimates are no "
                "calibration of this robot: fix the data (units, joint directions, point labels, "
                "station column) and identify again")
    if document.get("plausible") is False:
        problems = (document.get("plausibility") or {}).get("problems") or []
        shown = f" ({'; '.join(str(p) for p in problems[:2])})" if problems else ""
        return (f"the identification failed the plausibility check (plausible: false, kept with "
                f"--accept-implausible){shown}; fix the data and identify again")
    half = {}
    for p in document.get("parameters") or []:
        try:
            lo, hi = p["ci95"]
            half[p["name"]] = max(0.0, (float(hi) - float(lo)) / 2.0)
        except (KeyError, TypeError, ValueError):
            pass
    sigma = document.get("sigma")
    sigma = float(sigma) if isinstance(sigma, (int, float)) and not isinstance(sigma, bool) else float("nan")
    known = document.get("known")
    known = tuple(known) if isinstance(known, list) else robot.known
    found = assess_fit(robot, dict(zip(robot.parameter_names, (float(v) for v in deviations))), tool_points,
                       converged=True, iterations=int(document.get("iterations") or 0), sigma=sigma,
                       known=known, length_scale=1.0, half_widths=half)
    if not found.plausible:
        return f"not a plausible calibration of {robot.name}: {found.summary()}; fix the data and identify again"
    return None
