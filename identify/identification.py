r"""``identify()``: robot parameters, tracker stations and tool points from measurements.

.. math::
    \min_{\pi, \{R_s, t_s\}, \{u_j\}} \sum_r \big\| L_r \big(y_r - t_s - R_s\, p_F(q_c, \pi)
    - R_s R_F(q_c, \pi)\, u_j\big)\big\|^2 \quad \text{s.t.}\quad lb \le \Delta\pi \le ub

(eq. 13 with a pose per station and per-point weights). Steps:

1. initial guess from the data alone (:mod:`identify.initial_guess`);
2. identifiability: full column rank of the column-scaled Jacobian, else an
   :class:`~model.errors.IdentifiabilityError` naming the combination;
3. "before": the nominal robot with best-fit stations and tool points
   (``before=False`` skips it, for Monte-Carlo loops);
4. the full fit, joint Gauss-Newton/Levenberg-Marquardt or the paper's
   two steps as variable projection (:mod:`identify.least_squares`);
5. uncertainty (:mod:`identify.uncertainty`) and residuals
   (:mod:`identify.residuals`, unless ``residual_analysis=False``);
6. gross errors (:mod:`identify.outliers`): every point and config tested
   against a fit without it; with ``outliers="exclude"`` steps 1-5 again on
   the rest, so covariance, intervals and z-scores are those of an ordinary fit;
7. plausibility of the final fit (:mod:`identify.plausibility`) and
   optionally a parametric bootstrap (:mod:`identify.sampling`).
"""

import numpy as np

from model.errors import IdentifiabilityError, OutlierError
from model.tool import moved_tcp
from model.unknowns import Unknowns

from .bounds import bound_vectors, parameter_bounds
from .identifiability import require_identifiable
from .initial_guess import initial_estimate
from .least_squares import NormalEquations, build_step, solve_joint, solve_step, solve_two_step
from .measurements import check_measurements
from .noise import isotropic_equivalent_variance, whitening
from .options import METHODS, IdentifyOptions
from .outliers import find_outliers, user_excluded_rows
from .plausibility import ImplausibleError, assess_fit, data_length_scale, scale_problem, tracker_noise_warning
from .problem import IdentificationProblem
from .residuals import analyse_residuals
from .result import IdentificationResult
from .uncertainty import posterior

__all__ = ["identify", "IdentifyOptions", "METHODS"]


def identify(robot, measurements, options=None, *, rng=None, **overrides):
    r"""Identify the robot's geometry, the tracker stations and the tool points.

    .. math:: \hat x = \arg\min_x \sum_r \|L_r (y_r - f_r(x))\|^2,\ lb \le \Delta\pi \le ub,
              \qquad \mathrm{cov}(\hat x) = s^2 (H^T W H)^{-1}

    Parameters
    ----------
    robot : Robot
        The nominal robot.
    measurements : Measurements
        Rows in the tracker frame of their station, [mm]; joints [deg or mm].
    options : IdentifyOptions, optional
        All settings (:mod:`identify.options`); default ``IdentifyOptions()``.
    rng : numpy.random.Generator, optional
        For ``options.sampling`` (default ``default_rng(0)``).
    **overrides
        Fields of :class:`IdentifyOptions` changed on top of ``options``
        (``identify(robot, m, fix=("px1",))``).

    Returns
    -------
    IdentificationResult
        With ``options.outliers`` ``"exclude"`` (the default) the ordinary fit
        of the points that are not gross errors; ``result.outliers`` lists
        those found and the user's ``exclude`` rows.

    Raises
    ------
    IdentifiabilityError
        The data cannot identify some unknowns (named in the message).
    ImplausibleError
        Data on another length scale than the model, a fit that did not
        converge, or deviations beyond the robot file's ``plausible`` limits
        (:mod:`identify.plausibility`), unless ``options.accept_implausible``.
    OutlierError
        More than ``max_outlier_fraction`` of the points look like gross errors.
    UserError
        Inconsistent input (unknown parameter, bad bounds, missing QP backend).
    """
    options = (IdentifyOptions() if options is None else options).replace(**overrides)
    check_measurements(measurements, robot)
    # 0. The data's length scale against the model's, before any fit (cm, inches, metres).
    length_scale = data_length_scale(measurements, robot)
    scale = scale_problem(length_scale)
    if scale and not options.accept_implausible:
        raise ImplausibleError(f"{measurements.source}: {scale}; nothing was identified "
                               "(--accept-implausible fits these data anyway)")
    user_rows = user_excluded_rows(measurements, options.exclude)
    if options.outliers == "off" and not user_rows.any():
        return _sample(_plausible(_fit(robot, measurements, options, length_scale), options), options, rng)
    kept = measurements.select(~user_rows) if user_rows.any() else measurements
    result = _fit(robot, kept, options, length_scale)
    if result.registration_suspect:   # the fit does not describe the data, for the reason the warning gives
        result.warnings.append("no outlier search: the fit with --known base does not describe these data "
                               "(see the base-frame warning); every point would look like a gross error")
        return _sample(_plausible(result, options), options, rng)
    # Gross errors are judged against the measurement model without the bounds (bounds are
    # knowledge about the parameters: one that excludes the truth must not make points look bad).
    problem, start = result.problem, result.state
    if user_rows.any() or result.at_bound:
        problem = IdentificationProblem(robot, measurements, result.unknowns,
                                        whitening(measurements.xyz, options.tracker_noise))
    if result.at_bound:
        start, _, _, _ = solve_joint(problem.with_row_weights(~user_rows), start,
                                     max_iterations=options.iteration_limit, tolerance=options.tolerance)
    free = np.ones(result.unknowns.size, dtype=bool)
    try:
        search = find_outliers(problem, start, free, user_rows, options, search=options.outliers != "off")
    except IdentifiabilityError:
        _plausible(result, options)   # an implausible fit names the likelier cause (swapped columns, units)
        raise
    found = search.outlier_rows
    n_found, n_tested = int(found.sum()), int((~user_rows).sum())
    messages = []
    cap = _outlier_cap(measurements, user_rows, options.max_outlier_fraction)
    if n_found and options.outliers == "exclude":
        if n_found > cap:
            _plausible(result, options)
            raise OutlierError(_too_many(search, measurements, n_found, n_tested, options))
        result = _fit(robot, measurements.select(~(user_rows | found)), options, length_scale)
        messages.append(f"{n_found} of {n_tested} measured points excluded as gross errors (outlier test at "
                        f"alpha {options.outlier_alpha:g}); the fit uses the other {n_tested - n_found}")
    elif n_found:
        messages.append(f"{n_found} of {n_tested} measured points look like gross errors (outlier test at "
                        f"alpha {options.outlier_alpha:g}); kept in the fit (--outliers detect)")
        if n_found > cap:
            messages.append(_too_many(search, measurements, n_found, n_tested, options))
    result.outliers = search.entries(measurements, excluded=options.outliers == "exclude")
    result.outlier_search = search
    result.warnings[:0] = messages
    return _sample(_plausible(result, options), options, rng)


def _outlier_cap(measurements, user_rows, fraction):
    """Most points that may be excluded: ``fraction`` of them, and at least one whole config."""
    per_config = np.bincount(measurements.config[~user_rows], minlength=measurements.n_configs)
    return max(fraction * int((~user_rows).sum()), int(per_config.max()))


def _too_many(search, measurements, n_found, n_tested, options):
    m = measurements
    worst = np.flatnonzero(search.outlier_rows)[np.argsort(-search.residual_mm[search.outlier_rows])][:3]
    named = ", ".join(f"config {m.config_ids[m.config[k]]} point {m.point[k]} ({search.residual_mm[k]:.3g} mm)"
                      for k in worst)
    return (f"{m.source}: {n_found} of {n_tested} points ({100.0 * n_found / n_tested:.1f} %) look like gross "
            f"errors, more than {100 * options.max_outlier_fraction:g} % (and more than one config): the data "
            f"or the model is wrong, not a few points (units, robot file, stations, a moving robot?); the worst: "
            f"{named}; --outliers detect lists them all, --outliers off fits everything")


def _plausible(result, options):
    """The final fit's plausibility: an :class:`ImplausibleError`, or with ``accept_implausible`` a warning."""
    plausibility = result.plausibility
    if plausibility is None or plausibility.plausible:
        return result
    messages = result.warnings
    registration = next((f" ({m})" for m in messages if m.startswith("with --known base")), "")
    if not options.accept_implausible:
        source = result.problem.measurements.source
        raise ImplausibleError(f"{source}: not a plausible calibration of {result.robot.name}: "
                               f"{plausibility.summary()}{registration}; nothing was written "
                               "(--accept-implausible keeps it, marked plausible: false)", plausibility)
    messages.insert(0, f"IMPLAUSIBLE calibration kept because of --accept-implausible (plausible: false "
                       f"in the report): {plausibility.summary(max_problems=10)}")
    return result


def _sample(result, options, rng):
    """The parametric bootstrap of ``options.sampling`` on the final fit."""
    if options.sampling:
        from model.progress import Progress

        from .sampling import parametric_bootstrap

        rng = np.random.default_rng(0) if rng is None else rng
        result.sampling = parametric_bootstrap(result, int(options.sampling), rng, qp_solver=options.qp_solver,
                                               tolerance=options.tolerance,
                                               progress=Progress(int(options.sampling), "sampling",
                                                                 unit="refits"))
    return result


def _fit(robot, measurements, options, length_scale):
    """The weighted least-squares fit of all ``measurements`` (steps 1-5 of the module docstring).

    Its plausibility is assessed (``result.plausibility``) but not enforced: :func:`_plausible`
    does that on the final fit, after the gross errors are out.
    """
    known = robot.known if options.known is None else options.known
    fix, tracker_noise, qp_solver, tolerance = (options.fix, options.tracker_noise, options.qp_solver,
                                                options.tolerance)
    method, rank_rtol, max_iterations = options.method, options.rank_rtol, options.iteration_limit
    unknowns = Unknowns.build(robot, known=known, fix=fix, station_ids=measurements.station_ids)
    all_bounds = parameter_bounds(robot, None if options.bounds is None else dict(options.bounds))
    lower, upper = bound_vectors(unknowns, all_bounds)
    L = whitening(measurements.xyz, tracker_noise)
    problem = IdentificationProblem(robot, measurements, unknowns, L, lower, upper)
    n_par, n_x = unknowns.n_parameters, unknowns.size
    names = unknowns.names

    # 1-2. Initial guess, identifiability at it.
    start = initial_estimate(robot, measurements, unknowns, whitening=L)
    r0, H0 = problem.linearize(start)
    require_identifiable(H0, names, problem.n_obs, source=measurements.source, rtol=rank_rtol,
                         N=NormalEquations.from_linearization(r0, H0).N)

    # 3. Before: nominal robot, best-fit stations and tool points.
    residuals = {}
    before_iterations = 0
    begin = start
    if options.before:
        begin, before_report, _, _ = solve_joint(problem, start, columns=np.arange(n_par, n_x),
                                                 max_iterations=max_iterations, tolerance=tolerance,
                                                 qp_solver=qp_solver)
        before_iterations = before_report.iterations
        if options.residual_analysis:
            residuals["before"] = analyse_residuals(problem.residuals(begin), measurements)

    # 4. The full fit from there.
    begin = problem.project(begin)
    if method == "joint":
        final, report, r, H = solve_joint(problem, begin, max_iterations=max_iterations,
                                          tolerance=tolerance, qp_solver=qp_solver)
    else:
        final, report, r, H = solve_two_step(problem, begin, max_iterations=max_iterations,
                                             tolerance=tolerance, qp_solver=qp_solver)
    x = problem.x_vector(final)
    cost = float(r @ r)

    # Bounds held at the optimum: the active set of the undamped step there.
    normal = report.normal
    active = np.zeros(n_x, dtype=bool)
    if np.any(np.isfinite(lower)) or np.any(np.isfinite(upper)):
        step = build_step(normal, np.arange(n_x), x, lower, upper)
        _, active = solve_step(step, qp_solver)
    free = ~active

    # 5. Uncertainty and residuals.
    variance_scale = isotropic_equivalent_variance(measurements.xyz, tracker_noise)
    unc = posterior(H, cost, free, names, variance_scale=variance_scale, N=normal.N)
    if not unc.condition * rank_rtol < 1.0:  # rank lost at the estimate (or NaN): name what
        require_identifiable(H[:, free], [n for n, f in zip(names, free) if f], problem.n_obs,
                             source=measurements.source, rtol=rank_rtol)
        raise IdentifiabilityError(f"{measurements.source}: the Jacobian at the estimate is singular; "
                                   "the data cannot identify all unknowns", names)
    if options.residual_analysis:
        residuals["after"] = analyse_residuals(problem.residuals(final), measurements)

    deviations = {name: float(v) for name, v in zip(robot.parameter_names, final.deviations)}
    station_poses = {sid: (final.station_rotations[s].copy(), final.station_translations[s].copy())
                     for s, sid in enumerate(measurements.station_ids)}
    ci95 = np.stack([x - unc.half_width, x + unc.half_width], axis=1)
    at_bound = {names[k] for k in np.flatnonzero(active)}

    messages = [f"{name} removed from the model (held at nominal): it {combo}"
                for name, combo in unknowns.removed]
    registration_suspect = False
    for name in unknowns.parameter_names:
        if name in at_bound:
            lo, hi = all_bounds[name]
            k = unknowns.index(name)
            side = f"lower bound {lo:g}" if abs(x[k] - lo) <= abs(x[k] - hi) else f"upper bound {hi:g}"
            messages.append(f"{name} ends on its {side}; it is held there in the covariance")
    if unc.condition > options.condition_warning:
        messages.append(f"poorly conditioned: the column-scaled Jacobian has condition number "
                        f"{unc.condition:.3g}; some parameters are barely separable by these data")
    parameter_set = set(unknowns.parameter_names)
    correlated = [(a, b, c) for a, b, c in unc.correlated
                  if a in parameter_set and b in parameter_set and abs(c) > options.correlation_threshold]
    for a, b, c in correlated:
        messages.append(f"{a} and {b} are strongly correlated ({c:+.3f})")
    if "base" in known and unc.sigma > options.registration_sigma:
        message = _registration_warning(problem, final, unc.sigma, report.converged,
                                        options.registration_ratio)
        if message:
            messages.insert(0, message)
            registration_suspect = True

    # Plausibility: a mistake in the data fitted "well" by an absurd geometry is an error (enforced
    # on the final fit by _plausible).
    plausibility = assess_fit(robot, deviations, final.tool_points, converged=report.converged,
                              iterations=report.iterations, sigma=unc.sigma, known=known,
                              length_scale=length_scale,
                              half_widths={n: float(unc.half_width[unknowns.index(n)])
                                           for n in unknowns.parameter_names})
    noise = tracker_noise_warning(unc.sigma, unc.chi2_dof, tracker_noise, options.noise_warning_ratio)
    if noise:
        messages.append(noise)

    result = IdentificationResult(
        robot=robot, unknowns=unknowns, estimate=x, deviations=deviations,
        tool_points=final.tool_points.copy(),
        tcp=moved_tcp(robot.tool_points, robot.tcp, final.tool_points),
        station_poses=station_poses, covariance=unc.covariance, std=unc.std, ci95=ci95,
        sigma=unc.sigma, chi2_dof=unc.chi2_dof, dof=unc.dof, at_bound=at_bound, cost=cost,
        iterations=report.iterations, converged=report.converged, method=method,
        residuals=residuals, before_iterations=before_iterations,
        step_iterations=(report.step1_iterations, report.step2_iterations),
        condition=unc.condition, correlated=correlated, warnings=messages, t95=unc.t95,
        known=tuple(known), fix=fix, bounds=all_bounds, tracker_noise=tracker_noise,
        state=final, problem=problem, options=options, plausibility=plausibility,
        registration_suspect=registration_suspect,
    )
    return result



def _registration_warning(problem, estimate, sigma, converged, ratio):
    r"""A warning when a fit with the base known is absurd because the data are not in the base frame.

    The test: a free rigid station fitted to the nominal robot and tool (Kabsch,
    :math:`\min_{R_s, t_s} \sum_r \|y_r - t_s - R_s p^{nom}_r\|^2`) explains the data
    ``ratio`` times better (RMS) than the whole identification with the stations
    held at the robot base frame. None when it does not (noisy but registered
    data) or when no station can be fitted.

    Parameters
    ----------
    problem : IdentificationProblem
    estimate : Estimate
        The identification's optimum.
    sigma : float, [mm]
    converged : bool
    ratio : float
    """
    from .initial_guess import fit_stations

    m, robot = problem.measurements, problem.robot
    try:
        rotations, translations = fit_stations(robot, m, robot.tool_points)
    except IdentifiabilityError:
        return None
    p = robot.positions(m.q)[m.config, m.point - 1]
    R, t = np.stack(rotations)[m.station], np.stack(translations)[m.station]
    free_rms = float(np.sqrt(np.mean((m.xyz - t - np.einsum("rab,rb->ra", R, p)) ** 2)))
    known_rms = float(np.sqrt(np.mean(problem.residuals(estimate) ** 2)))
    if not ratio * free_rms < known_rms:
        return None
    return (f"with --known base the fit leaves sigma {sigma:.4g} mm"
            f"{'' if converged else ' and does not converge'}, but a free tracker station fits the nominal "
            f"robot to {free_rms:.3g} mm RMS: the measurements do not look registered to the robot base "
            "frame; remove --known base to estimate the station pose")
