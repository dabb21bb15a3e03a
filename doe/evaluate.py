r"""Predicted and Monte-Carlo accuracy of a plan at the test pose(s).

Predicted (SPEC):

.. math:: \rho_0^2 = \sigma^2\,\frac{1}{n_0}\sum_{q_0}\mathrm{trace}(J_0 M^{-1} J_0^T)

Monte Carlo (paper eq. 31): each trial draws a true robot (random deviations,
station, tool points), simulates the plan's measurements, identifies, corrects
the joints of each test pose with the identified model (``compensate``) and
measures, with the TRUE robot, the distance of the TCP from the nominal
target :math:`p_d = p^{nom}_{TCP}(q_0)`:

.. math::
    \hat\rho_0 = \sqrt{\frac{1}{T n_0}\sum_{k}\sum_{q_0}
        \| p^{true}_{TCP}(q'_k) - p_d \|^2}

beside the uncompensated error :math:`\| p^{true}_{TCP}(q_0) - p_d \|`.
The 95% interval of :math:`\hat\rho_0` is the normal (CLT) interval of the mean
of the per-trial squared errors, mapped through the square root.

Decisions: a robot whose flange pose cannot be matched in 6-D (fewer than 6
joints, e.g. ``planar2r``) is compensated with ``position_only``; a trial whose
identification or compensation fails is counted in ``failures`` and left out
of the estimate.
"""

import time
from dataclasses import dataclass

import numpy as np

from model.errors import IdentifiabilityError, RobocalError
from model.progress import Progress
from model.unknowns import Unknowns

from .information import plan_rho0
from .plan import Plan
from .simulate import DEFAULT_DEVIATION_STD, simulate

__all__ = ["EvaluationResult", "evaluate", "predicted_rho0", "monte_carlo_trial",
           "rms_confidence_interval", "ProgressBar", "default_identifier", "unidentifiable_plan_error"]


@dataclass
class EvaluationResult:
    """Outcome of :func:`evaluate`.

    Attributes
    ----------
    rho0 : float, [mm]                 predicted
    trials : int                       Monte-Carlo trials run (0: prediction only)
    mc_rho0 : float or None, [mm]
    mc_ci95 : (float, float) or None, [mm]
    errors : array, shape (T, n_test_poses), [mm]
        Compensated TCP error of each trial and test pose (NaN for failed trials).
    uncompensated : array, shape (T, n_test_poses), [mm]
    failures : int
    time_s : float
    position_only : bool               compensation mode used
    """

    rho0: float
    trials: int = 0
    mc_rho0: float | None = None
    mc_ci95: tuple | None = None
    errors: np.ndarray | None = None
    uncompensated: np.ndarray | None = None
    failures: int = 0
    time_s: float = 0.0
    position_only: bool = False

    @property
    def uncompensated_rms(self):
        """RMS TCP error without compensation [mm] (None without trials)."""
        if self.uncompensated is None or not np.any(np.isfinite(self.uncompensated)):
            return None
        return float(np.sqrt(np.nanmean(self.uncompensated ** 2)))


def _plan_unknowns(robot, plan, known, fix, stations):
    """Unknowns of a plan's data: the plan's own stations when it has them; with them the
    station index and measured points of each pose (else None, None)."""
    if plan.has_stations:
        unknowns = Unknowns.build(robot, known=known, fix=fix, station_ids=plan.station_ids)
        return unknowns, plan.station_index(), plan.visible(robot.n_points)
    station_ids = tuple(f"S{s}" for s in range(1, (stations or 1) + 1))
    return Unknowns.build(robot, known=known, fix=fix, station_ids=station_ids), None, None


def predicted_rho0(robot, plan, test_poses, sigma, *, known=None, fix=(), stations=None):
    """SPEC's rho0 [mm] of ``plan`` at ``test_poses`` (K0, n_joints) [deg], noise ``sigma`` [mm]
    (a plan with stations: each pose from its station, only its visible points)."""
    unknowns, station, visible = _plan_unknowns(robot, plan, known, fix, stations)
    return plan_rho0(robot, plan.q, plan.repeats, unknowns, np.atleast_2d(test_poses), sigma,
                     station=station, visible=visible)


def unidentifiable_plan_error(robot, plan, *, known=None, fix=(), stations=None, source="the plan",
                              rank_rtol=1e-7):
    r"""The :class:`IdentifiabilityError` of a plan whose rho0 is infinite, naming the unknowns.

    The stacked plan Jacobian (each pose's rows ``F_i`` once; repeats do not change
    the rank), column-scaled, as ``identify`` checks its data
    (:func:`identify.identifiability.require_identifiable`): the null vectors of
    :math:`F D^{-1}` are the combinations of unknowns that no measurement of the plan sees.
    ``rank_rtol`` 1e-7 matches :func:`doe.information.rho0_from_information`, which calls
    M singular beyond condition 1e14 = (1e7)^2.

    Parameters
    ----------
    robot : Robot
    plan : Plan
    source : str
        The plan's file name.

    Returns
    -------
    IdentifiabilityError
    """
    from identify.identifiability import rank_report, require_identifiable

    from .information import measurement_rows

    unknowns, station, visible = _plan_unknowns(robot, plan, known, fix, stations)
    F = measurement_rows(robot, plan.q, unknowns, station=station, visible=visible).reshape(-1, unknowns.size)
    F = F[np.any(F != 0, axis=1)]
    short = (f": {F.shape[0]} distinct equations for {unknowns.size} unknowns"
             if F.shape[0] < unknowns.size else "")
    where = f"{source} ({plan.measurements} measurements, {plan.poses} poses{short})"
    if not rank_report(F, unknowns.names, rtol=rank_rtol).full_rank:
        try:
            require_identifiable(F, unknowns.names, F.shape[0], source=where, rtol=rank_rtol)
        except IdentifiabilityError as e:
            return e
    return IdentifiabilityError(f"{where} cannot identify every unknown: its information matrix is "
                                "numerically singular (rho0 infinite); add poses or use --fix / --known",
                                unknowns.names)


def rms_confidence_interval(squared_errors, level=0.95):
    r"""Interval of :math:`\sqrt{E[e^2]}` from samples of :math:`e^2` (CLT on their mean).

    .. math:: \big[\sqrt{\max(0, \bar m - z s/\sqrt{T})},\ \sqrt{\bar m + z s/\sqrt{T}}\big]

    Parameters
    ----------
    squared_errors : array, shape (T,), [mm^2]
    level : float

    Returns
    -------
    (float, float), [mm]
    """
    from statistics import NormalDist

    e2 = np.asarray(squared_errors, dtype=float)
    e2 = e2[np.isfinite(e2)]
    if e2.size < 2:
        return (float("nan"), float("nan"))
    z = NormalDist().inv_cdf(0.5 + level / 2.0)
    m = e2.mean()
    half = z * e2.std(ddof=1) / np.sqrt(e2.size)
    return (float(np.sqrt(max(m - half, 0.0))), float(np.sqrt(m + half)))


def default_identifier(robot, measurements, *, known=None, fix=()):
    """identify.identify, returning (deviations array [mm or deg], tool points (n, 3) [mm]).

    Without the "before" fit and the residual analysis, which a trial does not use.
    """
    import identify

    # Simulated clean data: the trial measures the fit that M^-1 predicts (all rows), so no outlier
    # search (it would also leave out about alpha of the trials' rows, and costs time).
    options = identify.IdentifyOptions(known=known, fix=fix, before=False, residual_analysis=False,
                                       outliers="off")
    result = identify.identify(robot, measurements, options)
    if not getattr(result, "converged", True):
        raise RobocalError("identification did not converge")
    return robot.deviation_vector(dict(result.deviations)), np.asarray(result.tool_points, dtype=float)


def _tcp(robot, q):
    return robot.positions(q, points=robot.tcp[None, :])[:, 0]


def monte_carlo_trial(robot, plan, test_poses, *, rng, sigma, known=None, fix=(),
                      deviation_std=DEFAULT_DEVIATION_STD, stations=None, position_only=None,
                      identifier=None):
    r"""One simulated calibration: compensated and uncompensated TCP errors at the test poses.

    Parameters
    ----------
    robot : Robot (nominal)
    plan : Plan
    test_poses : array, shape (K0, n_joints), [deg]
    rng : numpy.random.Generator
    sigma : float, [mm]
    identifier : callable (robot, measurements, known=, fix=) -> (deviations, tool_points)
        Default :func:`default_identifier` (``identify.identify``).

    Returns
    -------
    compensated : array, shape (K0,), [mm]
        :math:`\| p^{true}_{TCP}(q') - p^{nom}_{TCP}(q_0) \|`
    uncompensated : array, shape (K0,), [mm]
        :math:`\| p^{true}_{TCP}(q_0) - p^{nom}_{TCP}(q_0) \|`
    """
    from identify.compensate import CalibratedModel, compensate, generic_rank

    identifier = default_identifier if identifier is None else identifier
    if position_only is None:
        position_only = generic_rank(robot, False) < 6
    q0 = np.atleast_2d(test_poses)
    measurements, truth = simulate(robot, plan, rng=rng, sigma=sigma, deviation_std=deviation_std,
                                   known=known, fix=fix, stations=stations)
    deviations, tool_points = identifier(robot, measurements, known=known, fix=fix)
    model = CalibratedModel(robot, np.asarray(deviations, float), np.asarray(tool_points, float))
    corrected = compensate(model, q0, position_only=position_only, check_limits=False, check_singular=False)
    true_robot = truth.true_robot()
    target = _tcp(robot, q0)
    compensated = np.linalg.norm(_tcp(true_robot, corrected.q) - target, axis=1)
    uncompensated = np.linalg.norm(_tcp(true_robot, q0) - target, axis=1)
    return compensated, uncompensated


def ProgressBar(total, label="Monte Carlo", stream=None):
    """Monte-Carlo progress on a terminal (:class:`model.progress.Progress` counting trials)."""
    return Progress(total, label, unit="trials", stream=stream)


def evaluate(robot, plan, *, test_poses=None, sigma=0.01, known=None, fix=(), trials=0, seed=0,
             deviation_std=DEFAULT_DEVIATION_STD, stations=None, identifier=None, progress=None,
             source="the plan"):
    r"""Predicted rho0 of ``plan`` and, with ``trials``, its Monte-Carlo estimate.

    Parameters
    ----------
    robot : Robot (nominal)
    plan : Plan or array, shape (N, n_joints), [deg]
    test_poses : array, shape (K0, n_joints), [deg]; default the robot's test pose
    sigma : float, [mm]
    known, fix : groups known and parameters held at nominal (as in identification)
    trials : int
    seed : int
        Trial k uses the k-th child of ``numpy.random.SeedSequence(seed)``.
    deviation_std : (float [mm], float [deg])
    identifier : callable, see :func:`monte_carlo_trial`
    progress : ProgressBar or None
    source : str
        The plan's file name, for messages.

    Returns
    -------
    EvaluationResult

    Raises
    ------
    IdentifiabilityError
        When the plan cannot identify every unknown (rho0 infinite), naming the
        dependent combination(s) (:func:`unidentifiable_plan_error`).
    UserError
        A test pose out of limits or near a singularity (it could not be compensated).
    """
    from .correctable import check_test_poses

    if not isinstance(plan, Plan):
        q = robot.check_joints(plan)
        plan = Plan(q, np.ones(q.shape[0], dtype=int))
    if test_poses is None:
        if robot.test_pose is None:
            raise IdentifiabilityError(f"robot {robot.name} has no test pose; give --test-pose")
        test_poses = robot.test_pose
    q0 = robot.check_joints(test_poses)
    rho0 = predicted_rho0(robot, plan, q0, sigma, known=known, fix=fix, stations=stations)
    if not np.isfinite(rho0):
        raise unidentifiable_plan_error(robot, plan, known=known, fix=fix, stations=stations, source=source)
    position_only = check_test_poses(robot, q0)   # correctable: within limits, away from singularities
    if trials <= 0:
        return EvaluationResult(rho0=rho0, position_only=position_only)
    start = time.perf_counter()
    children = np.random.SeedSequence(seed).spawn(trials)
    errors = np.full((trials, q0.shape[0]), np.nan)
    uncompensated = np.full((trials, q0.shape[0]), np.nan)
    failures = 0
    for k, child in enumerate(children):
        try:
            errors[k], uncompensated[k] = monte_carlo_trial(
                robot, plan, q0, rng=np.random.default_rng(child), sigma=sigma, known=known, fix=fix,
                deviation_std=deviation_std, stations=stations, position_only=position_only,
                identifier=identifier)
        except RobocalError:
            failures += 1
        if progress is not None:
            progress.update(k + 1)
    if progress is not None:
        progress.close()
    e2 = np.mean(errors ** 2, axis=1)
    ok = np.isfinite(e2)
    mc = float(np.sqrt(np.mean(e2[ok]))) if np.any(ok) else float("nan")
    return EvaluationResult(rho0=rho0, trials=trials, mc_rho0=mc, mc_ci95=rms_confidence_interval(e2[ok]),
                            errors=errors, uncompensated=uncompensated, failures=failures,
                            time_s=time.perf_counter() - start, position_only=position_only)
