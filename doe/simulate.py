r"""Synthetic calibration data: a perturbed robot measured by a laser tracker.

.. math::
    y_{ij} = t_s + R_s\,\big(p_F(q_i, \pi_0 + \Delta\pi) + R_F(q_i, \pi_0 + \Delta\pi)\,u_j\big) + e_{ij}

with true deviations :math:`\Delta\pi`, true tool points :math:`u_j` (nominal
plus a perturbation), a station pose :math:`(R_s, t_s)` per tracker placement
and noise :math:`e_{ij}`: isotropic with std :math:`\sigma` per coordinate, or
the tracker model (radial std A along the line of sight, transverse std
B + C·d, d the distance in m, C in µm per m).

Decisions where SPEC is silent:

- Deviations: every calibration parameter gets an independent normal
  deviation with std ``deviation_std[0]`` mm (lengths) or ``deviation_std[1]``
  deg (angles), default 0.5 mm and 0.05 deg, redrawn until it lies inside the
  parameter's bounds; parameters held by ``fix`` are exactly nominal.
- Non-geometric coefficients (robot files with a ``[nongeometric]`` table):
  normal with std ``nongeometric_std`` deg (default 0.01 deg, or the third
  entry of ``deviation_std``) for each harmonic amplitude; a compliance
  ``cJ`` gets the std that makes joint J's deflection at its largest gravity
  torque in the joint limits that many deg.
- Tool points: each coordinate of each reference point is perturbed with the
  length std; with the tool ``known`` they are exactly nominal.
- Stations: the tracker stands 2.5 to 5 m from the robot base (uniform
  azimuth, height 0 to 1.5 m) with an arbitrary (uniformly random) rotation;
  with the base ``known`` the single station is the robot base frame.
- Several stations: the robot executes the plan in passes (pass r visits every
  pose with more than r repeats, in plan order); that sequence of N
  measurements is cut into ``stations`` contiguous blocks of nearly equal
  size, the tracker being moved between blocks (``S1``, ``S2``, ...).
- A plan with tracker columns (``doe design --tracker``) fixes the stations:
  each pose is measured from its station, whose tracker stands at the plan's
  position (an arbitrary rotation), and only the plan's ``points`` are measured;
  ``stations`` must then be left unset.
- Missing points: exactly ``round(missing * rows)`` rows are dropped at random,
  never the last visible point of a measurement, so every measurement of the
  plan stays in the file.
- Config ids are ``1..N`` in execution order.
"""

from dataclasses import dataclass, field

import numpy as np

from identify.measurements import Measurements
from identify.residuals import summarize
from model.errors import UserError
from model.robot_file import robot_to_dict
from model.rotations import rotation_from_vector, vector_from_rotation
from model.tool import moved_tcp
from model.unknowns import Unknowns

from .plan import Plan

__all__ = ["Truth", "simulate", "execution_order", "random_station_pose",
           "truth_document", "station_rotation", "DEFAULT_DEVIATION_STD"]

#: default std of the simulated deviations: (lengths [mm], angles [deg]).
DEFAULT_DEVIATION_STD = (0.5, 0.05)
#: default spread of the non-geometric terms [deg]: harmonic amplitudes, largest gravity deflections.
DEFAULT_NONGEOMETRIC_STD = 0.01


@dataclass(frozen=True, eq=False)
class Truth:
    """The true values behind a simulated data set.

    Attributes
    ----------
    robot : Robot
        The nominal robot.
    deviations : array, shape (n_params,), [mm or deg]
        True parameter deviations, model order.
    tool_points : array, shape (n_points, 3), [mm]
        True reference points in F.
    station_poses : dict str -> (R array (3, 3), t array (3,) [mm])
        True base-to-tracker transform of each station, ``y = t + R p``.
    sigma : float or None
        Isotropic noise std [mm] (None with the tracker model).
    tracker_noise : tuple (A [mm], B [mm], C [um/m]) or None
    noise : array, shape (n_rows, 3), [mm]
        The noise added to each row of the measurements.
    known : tuple of str
        Groups that were exactly nominal (``"base"``, ``"tool"``).
    fix : tuple of str
        Parameters that were exactly nominal.
    """

    robot: object
    deviations: np.ndarray
    tool_points: np.ndarray
    station_poses: dict
    sigma: float | None
    tracker_noise: tuple | None
    noise: np.ndarray
    known: tuple = ()
    fix: tuple = ()
    info: dict = field(default_factory=dict)

    @property
    def tcp(self):
        """True TCP in F [mm]: the nominal TCP moved with the true reference points."""
        return moved_tcp(self.robot.tool_points, self.robot.tcp, self.tool_points)

    def true_robot(self):
        """The true robot: nominal plus deviations, true tool points and TCP."""
        return self.robot.calibrated(self.deviations, self.tool_points)

    def deviation_dict(self):
        """Mapping name -> true deviation [mm or deg]."""
        return dict(zip(self.robot.parameter_names, (float(v) for v in self.deviations)))


def execution_order(plan):
    """Indices into ``plan.q`` of the N measurements, in the order the robot executes them.

    Pass r (r = 0, 1, ...) visits, in plan order, every pose with more than r repeats.

    Returns
    -------
    array of int, shape (N,)
    """
    repeats = np.asarray(plan.repeats, dtype=int)
    order = []
    for r in range(int(repeats.max())):
        order.extend(int(i) for i in np.flatnonzero(repeats > r))
    return np.array(order, dtype=int)


def random_station_pose(rng, distance=(2500.0, 5000.0), height=(0.0, 1500.0)):
    r"""A tracker placement: position c in the robot base frame, arbitrary rotation R.

    .. math:: y = t + R\,p, \qquad t = -R\,c

    Parameters
    ----------
    rng : numpy.random.Generator
    distance : (float, float), [mm]
        Range of the horizontal distance of the tracker from the base origin.
    height : (float, float), [mm]
        Range of the tracker's height in the base frame.

    Returns
    -------
    R : array, shape (3, 3)
    t : array, shape (3,), [mm]
    """
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    d = rng.uniform(*distance)
    c = np.array([d * np.cos(azimuth), d * np.sin(azimuth), rng.uniform(*height)])
    # Uniform random rotation from a random unit quaternion.
    w, x, y, z = rng.normal(size=4)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return R, -R @ c


def nongeometric_stds(robot, spread_deg, n_configs=200, seed=0):
    """Std of each non-geometric coefficient for a spread of ``spread_deg`` [deg].

    Harmonics: ``spread_deg``; compliance ``cJ``: ``spread_deg`` over the largest
    |tau_J| [kN·m] at ``n_configs`` configurations drawn in the joint limits
    (own generator: the campaign's random stream is not touched).

    Returns dict name -> std [deg per kN·m or deg].
    """
    ng = robot.nongeometric
    if ng is None:
        return {}
    lim = robot.joint_limits
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n_configs, robot.n_joints))
    top = np.abs(ng.basis(q)).max(axis=0)
    out = {}
    for name, unit, t in zip(ng.term_names, ng.term_units, top):
        out[name] = spread_deg / t if unit != "deg" and t > 0 else (0.0 if unit != "deg" else spread_deg)
    return out


def _draw_deviations(robot, rng, deviation_std, fix, nongeometric_std=DEFAULT_NONGEOMETRIC_STD,
                     max_draws=1000):
    length_std, angle_std = deviation_std[:2]
    bounds = robot.parameter_bounds
    dev = np.zeros(len(robot.parameter_names))
    term_std = nongeometric_stds(robot, nongeometric_std)
    for k, (name, unit) in enumerate(zip(robot.parameter_names, robot.parameter_units)):
        if name in fix:
            continue
        std = term_std[name] if name in term_std else length_std if unit == "mm" else angle_std
        lo, hi = bounds.get(name, (-np.inf, np.inf))
        for _ in range(max_draws):
            v = rng.normal(0.0, std)
            if lo <= v <= hi:
                break
        else:
            v = float(np.clip(0.0, lo, hi))
        dev[k] = v
    return dev


def _drop_rows(config, n_rows, missing, rng):
    """Mask of the rows kept: round(missing * n_rows) dropped, each config keeping >= 1 row."""
    keep = np.ones(n_rows, dtype=bool)
    n_drop = int(round(missing * n_rows))
    if n_drop == 0:
        return keep
    left = np.bincount(config)
    dropped = 0
    for r in rng.permutation(n_rows):
        if dropped == n_drop:
            break
        if left[config[r]] > 1:
            keep[r] = False
            left[config[r]] -= 1
            dropped += 1
    return keep


def simulate(robot, plan_or_q, *, rng, sigma=0.01, tracker_noise=None,
             deviation_std=DEFAULT_DEVIATION_STD, stations=None, missing=0.0, known=None, fix=(),
             deviations=None, tool_points=None, station_poses=None, nongeometric_std=None):
    r"""One synthetic measurement campaign of a plan.

    .. math::
        y_{ij} = t_s + R_s\,\big(p_F(q_i, \pi_0+\Delta\pi) + R_F(q_i, \pi_0+\Delta\pi)\,u_j\big) + e_{ij}

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    plan_or_q : Plan or array, shape (N, n_joints), [deg or mm]
        A plan (executed in passes, see :func:`execution_order`) or the joint
        values of each measurement in order.
    rng : numpy.random.Generator
    sigma : float, [mm]
        Isotropic noise std per coordinate (ignored with ``tracker_noise``).
    tracker_noise : (A [mm], B [mm], C [um per m]) or None
        Tracker error model, the covariance of :func:`identify.noise.tracker_covariance`.
    deviation_std : (float [mm], float [deg]) or (float [mm], float [deg], float [deg])
        Std of the random deviations of lengths and angles (and of the tool
        point coordinates, with the length std); a third entry is ``nongeometric_std``.
    nongeometric_std : float, [deg], optional
        Spread of the non-geometric terms (see :func:`nongeometric_stds`); default
        the third entry of ``deviation_std``, else :data:`DEFAULT_NONGEOMETRIC_STD`.
    stations : int, optional
        Number of tracker placements (default 1); not with a plan that has stations.
    missing : float in [0, 1)
        Fraction of the point rows dropped (never a measurement's last point).
    known : tuple of str or None
        Groups exactly nominal (default the robot file's ``known``): ``"base"``
        puts the single station at the robot base frame, ``"tool"`` keeps the
        nominal tool points.
    fix : tuple of str
        Parameters exactly nominal.
    deviations, tool_points, station_poses : optional
        Impose the true deviations (mapping or array [mm or deg]), true tool
        points (n_points, 3) [mm], or station poses (list of (R, t)) instead
        of drawing them.

    Returns
    -------
    measurements : identify.measurements.Measurements
    truth : Truth
    """
    known = robot.known if known is None else tuple(known)
    fix = tuple(fix)
    for name in fix:
        robot.parameter_index(name)  # raises UnknownParameterError
    planned = isinstance(plan_or_q, Plan) and plan_or_q.has_stations
    if planned and stations is not None:
        raise UserError(f"--stations {stations}: the plan fixes the tracker stations and the points each "
                        "pose shows (its station and points columns); leave --stations out")
    visible = None
    if isinstance(plan_or_q, Plan):
        order = execution_order(plan_or_q)
        q_all = plan_or_q.q[order]
        if planned:
            visible = plan_or_q.visible(robot.n_points)[order]
            planned_station = plan_or_q.station_index()[order]
            stations = len(plan_or_q.station_ids)
    else:
        q_all = robot.check_joints(plan_or_q)
    N = q_all.shape[0]
    stations = 1 if stations is None else int(stations)
    if stations < 1:
        raise UserError(f"--stations {stations}: expected at least 1")
    if "base" in known and stations > 1:
        raise UserError(f"--stations {stations}: robot {robot.name} has a known base "
                        "(the tracker frame is the robot base frame); use one station")
    if stations > N:
        raise UserError(f"--stations {stations}: more stations than the {N} measurements of the plan")
    if not 0.0 <= missing < 1.0:
        raise UserError(f"--missing {missing}: expected a fraction in [0, 1)")
    if sigma is not None and sigma < 0:
        raise UserError(f"--sigma {sigma}: expected a std >= 0 in mm")
    if tracker_noise is not None:
        tracker_noise = tuple(float(v) for v in tracker_noise)
        if len(tracker_noise) != 3 or any(v < 0 for v in tracker_noise):
            raise UserError(f"--tracker-noise {tracker_noise}: expected A,B,C >= 0 (mm, mm, um per m)")
    deviation_std = tuple(float(v) for v in deviation_std)
    if len(deviation_std) not in (2, 3) or any(v < 0 for v in deviation_std):
        raise UserError(f"--deviation-std {deviation_std}: expected MM,DEG[,NONGEOMETRIC_DEG] >= 0")
    if nongeometric_std is None:
        nongeometric_std = deviation_std[2] if len(deviation_std) == 3 else DEFAULT_NONGEOMETRIC_STD
    if not nongeometric_std >= 0:
        raise UserError(f"--nongeometric-std {nongeometric_std}: expected a std >= 0 in deg")

    # True geometry.
    if deviations is None:
        dev = _draw_deviations(robot, rng, deviation_std, set(fix), nongeometric_std)
    else:
        dev = robot.deviation_vector(deviations)
    if tool_points is not None:
        u = np.array(tool_points, dtype=float).reshape(robot.n_points, 3)
    elif "tool" in known:
        u = robot.tool_points.copy()
    else:
        u = robot.tool_points + rng.normal(0.0, deviation_std[0], size=robot.tool_points.shape)
    station_ids = plan_or_q.station_ids if planned else tuple(f"S{s}" for s in range(1, stations + 1))
    if station_poses is not None:
        poses = [(np.asarray(R, float), np.asarray(t, float)) for R, t in station_poses]
        if len(poses) != stations:
            raise ValueError(f"station_poses: expected {stations} poses, got {len(poses)}")
    elif "base" in known:
        poses = [(np.eye(3), np.zeros(3))] * stations
    elif planned:
        # The tracker where the plan puts it, turned arbitrarily: y = R (p - c).
        poses = []
        for sid in station_ids:
            R, _ = random_station_pose(rng)
            poses.append((R, -R @ np.asarray(plan_or_q.trackers[sid], dtype=float)))
    else:
        poses = [random_station_pose(rng) for _ in range(stations)]
    station_of_config = planned_station if planned else (np.arange(N) * stations) // N

    # Rows: every (config, point).
    n_pts = robot.n_points
    p_base = robot.positions(q_all, dev, points=u)                         # (N, n_pts, 3)
    Rs = np.stack([R for R, _ in poses])[station_of_config]                 # (N, 3, 3)
    ts = np.stack([t for _, t in poses])[station_of_config]                 # (N, 3)
    y = ts[:, None, :] + np.einsum("kab,knb->kna", Rs, p_base)              # (N, n_pts, 3)
    config = np.repeat(np.arange(N), n_pts)
    point = np.tile(np.arange(1, n_pts + 1), N)
    y = y.reshape(-1, 3)
    if tracker_noise is not None:
        A, B, C = tracker_noise
        d = np.linalg.norm(y, axis=1)
        r = y / np.where(d > 0, d, 1.0)[:, None]
        s = B + 1e-6 * C * d
        g = rng.normal(size=y.shape)
        # s g + (A - s)(r.g) r has covariance A^2 r r^T + s^2 (I - r r^T), identify.noise's model
        noise = s[:, None] * g + ((A - s) * np.einsum("ni,ni->n", r, g))[:, None] * r
        sigma_out = None
    else:
        noise = rng.normal(0.0, 1.0, size=y.shape) * float(sigma)
        sigma_out = float(sigma)
    n_unseen = 0 if visible is None else int(np.sum(~visible))   # the plan's points not seen: not "missing"
    if visible is None:
        keep = _drop_rows(config, config.size, missing, rng)
    else:
        seen = visible.reshape(-1)
        keep = np.zeros(config.size, dtype=bool)
        keep[seen] = _drop_rows(config[seen], int(seen.sum()), missing, rng)
    measurements = Measurements(
        config_ids=tuple(str(k) for k in range(1, N + 1)),
        q=np.array(q_all),
        station_ids=station_ids,
        config=config[keep],
        point=point[keep],
        station=station_of_config[config[keep]],
        xyz=(y + noise)[keep],
        source="<simulated>",
        has_station_column=stations > 1 or planned,
    )
    truth = Truth(robot=robot, deviations=dev, tool_points=u,
                  station_poses=dict(zip(station_ids, poses)), sigma=sigma_out,
                  tracker_noise=tracker_noise, noise=noise[keep], known=known, fix=fix,
                  info={"deviation_std": list(deviation_std[:2]), "stations": stations,
                        **({"nongeometric_std": float(nongeometric_std)} if robot.nongeometric else {}),
                        "missing": float(missing), "rows_dropped": int(np.sum(~keep)) - n_unseen, "not_visible": n_unseen})
    return measurements, truth


def truth_document(truth, **extra):
    """``truth.json``: result.json's layout with the true values as estimates.

    std are 0, ci95 the single true value, ``covariance`` a zero matrix over the
    unknowns (so that ``compensate --result truth.json`` compensates with the
    true robot). ``noise`` gives the statistics of the noise actually added,
    ``simulation`` the settings; ``extra`` items are added at the top level.
    """
    robot = truth.robot
    parameters = []
    for name, unit, nominal, d in zip(robot.parameter_names, robot.parameter_units,
                                      robot.nominal, truth.deviations):
        estimate = float(nominal + d)
        parameters.append({"name": name, "unit": unit, "nominal": float(nominal), "estimate": estimate,
                           "deviation": float(d), "std": 0.0, "ci95": [estimate, estimate],
                           "at_bound": False, "fixed": name in truth.fix})
    stations = [{"id": sid, "translation": [float(v) for v in t],
                 "rotation": [float(v) for v in np.degrees(vector_from_rotation(R))],
                 "std": [0.0] * 6, "known": "base" in truth.known}
                for sid, (R, t) in truth.station_poses.items()]
    tool = [{"point": j + 1, "estimate": [float(v) for v in p], "std": [0.0, 0.0, 0.0],
             "known": "tool" in truth.known}
            for j, p in enumerate(truth.tool_points)]
    unknowns = Unknowns.build(robot, known=truth.known, fix=truth.fix,
                              station_ids=tuple(truth.station_poses))
    noise = ({"sigma": truth.sigma} if truth.tracker_noise is None else
             {"tracker_noise": {"radial_mm": truth.tracker_noise[0], "transverse_mm": truth.tracker_noise[1],
                                "transverse_um_per_m": truth.tracker_noise[2]}})
    if truth.tracker_noise is None:
        sigma = truth.sigma
    else:
        sigma = float(np.sqrt(np.mean(truth.noise ** 2))) if truth.noise.size else 0.0
    document = {
        "schema_version": 1,
        "robot": robot_to_dict(robot),
        "parameters": parameters,
        "stations": stations,
        "tool_points": tool,
        "tcp": [float(v) for v in truth.tcp],
        "sigma": sigma,
        "noise": summarize(truth.noise).as_dict(),
        # result.json's remaining fields, for the truth: the noise is its residual.
        "chi2_dof": 1.0 if truth.tracker_noise is not None else sigma ** 2,   # as identify defines it
        "residuals": {"after": summarize(truth.noise).as_dict()},
        "iterations": 0,
        "converged": True,
        "known": list(truth.known),
        "fix": list(truth.fix),
        "covariance": {"names": list(unknowns.names),
                       "matrix": [[0.0] * unknowns.size for _ in range(unknowns.size)]},
        "simulation": {**truth.info, **noise, "known": list(truth.known), "fix": list(truth.fix)},
    }
    document.update(extra)
    return document


def station_rotation(rotation_deg):
    """Rotation matrix of a rotation vector given in deg (as in result.json's ``stations``)."""
    return rotation_from_vector(np.radians(np.asarray(rotation_deg, dtype=float)))
