r"""Continuous refinement of an exact design's poses in joint space.

.. math::
    \min_{q_1..q_m} \log\Phi\Big(\sum_i r_i F_i(q_i)^T F_i(q_i)\Big)
    \quad\text{s.t.}\quad q^{\min} + \delta \le q_i \le q^{\max} - \delta,\;
    g(q_i) \ge 0

(the paper's gradient stage, Section 7.2), with the repeats :math:`r_i` fixed.
The gradient is

.. math::
    \frac{\partial \Phi}{\partial q_{ik}} = 2\, r_i \,\Big\langle F_i\, G,\;
    \frac{\partial F_i}{\partial q_{ik}} \Big\rangle, \qquad G = \frac{\partial\Phi}{\partial M},

with :math:`\partial F_i/\partial q_{ik}` by central differences of the
measurement Jacobian, all poses and joints in one vectorized call. The
constraints g are those of :class:`doe.feasibility.Feasibility` (work cell
less its margin, keep-out boxes for points and link capsules) and, with
tracker placements, the incidence and line-of-sight margins of the points each
pose was designed to show; the work-cell rows use the analytic joint Jacobian
of the points, the others forward differences (one call per joint for all
poses). Each pose keeps its station and the set of points it shows: the rows
of the criterion are those points' rows, and a move after which the tracker
sees a different set (a point lost or gained) is rejected. A refined plan is
accepted only when it is feasible (checked exactly, not through the
optimiser's tolerance) and better.
"""

from dataclasses import dataclass

import numpy as np

from .information import measurement_rows
from .robustness import ROBUST_EFFICIENCY, PriorGeometries, prior_efficiency

__all__ = ["RefinedPoses", "refine_poses", "refine_group", "plan_value_and_gradient"]


@dataclass
class RefinedPoses:
    """Outcome of :func:`refine_poses`.

    q : array, shape (m, n_joints), [deg or mm]   the poses kept (refined or the start)
    value : float                                   criterion value at q
    start_value : float                             criterion value at the start
    accepted : bool                                 True when the refined poses replaced the start
    iterations : int
    message : str
    """

    q: np.ndarray
    value: float
    start_value: float
    accepted: bool
    iterations: int
    message: str


def plan_value_and_gradient(robot, unknowns, q, repeats, criterion, scale, *, step=1e-3, station=None,
                            visible=None, fixed_information=None):
    r"""Criterion of a plan and its gradient with respect to the joints.

    .. math::
        \Phi\Big(\sum_i r_i F_i^T F_i\Big), \qquad
        \frac{\partial \Phi}{\partial q_{ik}} = 2 r_i \Big\langle F_i G, \frac{\partial F_i}{\partial q_{ik}}\Big\rangle

    Parameters
    ----------
    robot : model.Robot
    unknowns : model.unknowns.Unknowns
    q : array, shape (m, n_joints), [deg or mm]
    repeats : array, shape (m,)
    criterion : doe.criteria.Criterion
        In the column-scaled coordinates given by ``scale``.
    scale : array, shape (n_x,)
    step : float
        Central-difference step of the measurement rows [deg or mm].
    station, visible : arrays (m,) and (m, n_points), optional
        Station index and measured points of each pose (:func:`doe.information.measurement_rows`).
    fixed_information : array, shape (n_x, n_x), optional
        Information of the plan's other poses, held fixed (scaled coordinates), added to M.

    Returns
    -------
    value : float
        ``inf`` (with a zero gradient) when the plan's M is singular.
    gradient : array, shape (m, n_joints), [per deg or per mm]
    """
    q = robot.check_joints(q)
    m, nj = q.shape
    r = np.asarray(repeats, dtype=float)
    # The rows at the poses and, for central differences, at every pose moved along every
    # joint, in one call.
    eye = np.eye(nj) * step
    qp = (q[:, None, :] + eye[None]).reshape(-1, nj)
    qm = (q[:, None, :] - eye[None]).reshape(-1, nj)
    kw = {}
    if station is not None:
        kw["station"] = np.concatenate([station, np.repeat(station, nj), np.repeat(station, nj)])
    if visible is not None:
        kw["visible"] = np.concatenate([visible, np.repeat(visible, nj, axis=0), np.repeat(visible, nj, axis=0)])
    rows = measurement_rows(robot, np.concatenate([q, qp, qm]), unknowns, **kw)
    F = rows[:m] * scale
    M = np.einsum("i,ira,irb->ab", r, F, F)
    if fixed_information is not None:
        M = M + fixed_information
    v = float(criterion.value(M))
    if not np.isfinite(v):
        return v, np.zeros((m, nj))
    G = criterion.gradient(M)
    dF = (rows[m:m + m * nj] - rows[m + m * nj:]) * scale
    dF = dF.reshape(m, nj, F.shape[1], F.shape[2]) / (2 * step)
    grad = 2.0 * r[:, None] * np.einsum("ira,ikra->ik", F @ G, dF)
    return v, grad


def _log_value(criterion, value):
    # D is already a logarithm; the others are variances.
    return value / criterion.p if criterion.name == "D" else np.log(value)


def refine_poses(robot, unknowns, q, repeats, criterion, scale, *, group_size=24, **options):
    """Refine the poses of an exact design under joint-limit and work-cell constraints.

    Up to ``group_size`` poses are refined together (one optimisation over all their
    joints); more are refined in groups of at most that many, in turn, the other poses'
    information held fixed (block coordinate descent, one sweep: the optimiser's cost
    grows with the cube of its variables, the sweep's linearly with m). The other
    parameters are those of :func:`refine_group`.

    Returns
    -------
    RefinedPoses
    """
    q = robot.check_joints(q).copy()
    q0_all = q.copy()
    r = np.asarray(repeats, dtype=float)
    m = q.shape[0]
    if m <= group_size:
        return refine_group(robot, unknowns, q, r, criterion, scale, **options)
    station, visible = options.pop("station", None), options.pop("visible", None)
    prior = options.pop("prior", None)
    robust_efficiency = options.pop("robust_efficiency", ROBUST_EFFICIENCY)
    feasibility = options.get("feasibility")
    tracked = feasibility is not None and feasibility.has_trackers
    if tracked:
        station = np.zeros(m, dtype=int) if station is None else np.asarray(station, dtype=int)
        visible = feasibility.visible(q, station) if visible is None else np.asarray(visible, dtype=bool)

    def rows_of(g, qq):
        kw = {"station": station[g], "visible": visible[g]} if tracked else {}
        return measurement_rows(robot, qq, unknowns, **kw) * scale, kw

    F, _ = rows_of(np.arange(m), q)
    A = np.einsum("ira,irb->iab", F, F) * r[:, None, None]
    total = A.sum(axis=0)
    start_value = float(criterion.value(total))
    n_groups = -(-m // group_size)
    groups = np.array_split(np.arange(m), n_groups)
    accepted, iterations, messages = False, 0, []
    for g in groups:
        fixed = total - A[g].sum(axis=0)
        _, kw = rows_of(g, q[g])
        rp = refine_group(robot, unknowns, q[g], r[g], criterion, scale, fixed_information=fixed, **kw,
                          prior=False, **options)
        iterations += rp.iterations
        if rp.accepted:
            q[g] = rp.q
            Fg, _ = rows_of(g, rp.q)
            A[g] = np.einsum("ira,irb->iab", Fg, Fg) * r[g][:, None, None]
            total = fixed + A[g].sum(axis=0)
            accepted = True
        messages.append(rp.message)
    value = float(criterion.value(total))
    if accepted and value < start_value and prior is not False:
        # The groups were refined without the prior test (it needs the whole plan): test it now.
        prior = PriorGeometries(robot) if prior is None else prior
        kw = {"station": station, "visible": visible} if tracked else {}
        q_start = robot.check_joints(q0_all)
        limit = min(robust_efficiency, prior_efficiency(prior, unknowns, q_start, r, criterion, scale, **kw))
        if prior_efficiency(prior, unknowns, q, r, criterion, scale, **kw) < limit:
            return RefinedPoses(q_start, start_value, start_value, False, iterations,
                                "refined groups of poses whose prediction does not hold at the prior")
    if accepted and value < start_value:
        return RefinedPoses(q, value, start_value, True, iterations,
                            f"{n_groups} groups of poses: " + "; ".join(messages))
    return RefinedPoses(q0_all, start_value, start_value, False, iterations,
                        "no feasible improvement in any group")


def refine_group(robot, unknowns, q, repeats, criterion, scale, *, step=1e-3, max_iterations=150,
                 ftol=1e-10, box_margin=1e-6, variable_scale=None, prior=None,
                 robust_efficiency=ROBUST_EFFICIENCY, feasibility=None, station=None, visible=None,
                 fixed_information=None):
    """Refine the poses together under joint-limit and work-cell constraints.

    Parameters
    ----------
    robot : model.Robot
    unknowns : model.unknowns.Unknowns
    q : array, shape (m, n_joints), [deg or mm]
        Feasible starting poses.
    repeats : array of int, shape (m,)
    criterion : doe.criteria.Criterion
        In the column-scaled coordinates given by ``scale``.
    scale : array, shape (n_x,)
        Column scale of the measurement rows.
    step : float
        Central-difference step on the joints [deg or mm].
    max_iterations : int
    ftol : float
        Optimiser tolerance on the (logarithmic) objective.
    box_margin : float
        The work-cell box is shrunk by this much [mm] during the optimisation.
    variable_scale : array, shape (n_joints,), optional
        The optimiser works on ``q / variable_scale``; default one radian
        (57.3 deg) for revolute joints and 100 mm for prismatic ones, which
        keeps the quasi-Newton start well scaled.
    prior : doe.robustness.PriorGeometries or False, optional
        Geometries drawn from the deviation prior (default 8, seed 0). A refined plan is
        accepted only when its criterion holds there: efficiency at every drawn geometry
        against its nominal value of at least ``robust_efficiency`` (or the start's, if
        lower), :func:`doe.robustness.prior_efficiency`. The test-pose criterion alone
        rewards plans that leave directions unseen from the test pose barely determined;
        their rho0 holds only at the nominal geometry (seen: a 6-pose kr270 plan predicted
        3.5 um and gave 43 um in Monte Carlo with 0.5 mm deviations). Among the improving
        feasible points the optimiser evaluated, the best that passes is kept. ``False``:
        no test (with ``fixed_information`` the caller tests the whole plan).
    robust_efficiency : float
        See ``prior``; 1/1.02^2: rho0 within 2% of its prediction at every drawn geometry.
    feasibility : doe.feasibility.Feasibility, optional
        Margins, keep-out boxes and trackers (default: the joint limits and the
        work-cell box alone).
    station : int array (m,), optional
        Tracker placement of each pose (index into ``feasibility.trackers``).
    visible : bool array (m, n_points), optional
        The points each pose shows its tracker; kept unchanged.
    fixed_information : array, shape (n_x, n_x), optional
        Information of the plan's other poses, held fixed (scaled coordinates).

    Returns
    -------
    RefinedPoses
    """
    from scipy.optimize import minimize

    from .feasibility import Feasibility

    if feasibility is None:
        feasibility = Feasibility.build(robot, joint_margin=0.0)
    q0 = robot.check_joints(q).copy()
    r = np.asarray(repeats, dtype=float)
    m, nj = q0.shape
    lim = feasibility.joint_limits
    box = feasibility.workcell
    tracked = feasibility.has_trackers
    if tracked:
        station = np.zeros(m, dtype=int) if station is None else np.asarray(station, dtype=int)
        visible = feasibility.visible(q0, station) if visible is None else np.asarray(visible, dtype=bool)
    rows_kw = {"station": station, "visible": visible} if tracked else {}

    def rows(qq):
        return measurement_rows(robot, qq, unknowns, **rows_kw) * scale

    fixed = 0.0 if fixed_information is None else fixed_information

    def information_of(F):
        return np.einsum("i,ira,irb->ab", r, F, F) + fixed

    def value_of(qq):
        return float(criterion.value(information_of(rows(qq))))

    def feasible_poses(qq):
        """Exact checks per pose: margins, work cell, keep-out, and the same visible points."""
        geometry = feasibility.geometry(qq)
        ok = feasibility.feasible(qq, geometry)
        if tracked:
            ok &= np.all(feasibility.visible(qq, station, geometry) == visible, axis=1)
        return ok

    def feasible(qq):
        return bool(np.all(feasible_poses(qq)))

    start_value = value_of(q0)
    if prior is None:
        prior = PriorGeometries(robot)
    improving = []                       # (value, poses) of feasible improving points, tested at the end

    def robust_best():
        """The best improving point whose prediction holds at the prior geometries (or None)."""
        if not prior:
            return min(improving, key=lambda t: t[0]) if improving else None
        limit = min(robust_efficiency, prior_efficiency(prior, unknowns, q0, r, criterion, scale, **rows_kw))
        for v, qq in sorted(improving, key=lambda t: t[0])[:12]:
            if prior_efficiency(prior, unknowns, qq, r, criterion, scale, **rows_kw) >= limit:
                return v, qq
        return None
    if not np.isfinite(start_value):
        return RefinedPoses(q0, start_value, start_value, False, 0, "singular start")
    if variable_scale is None:
        variable_scale = [180.0 / np.pi if t == "revolute" else 100.0 for t in robot.joint_types]
    vs = np.tile(np.asarray(variable_scale, dtype=float), m)
    best = {"value": start_value, "q": q0}

    def objective(x):
        qq = (x * vs).reshape(m, nj)
        v, grad = plan_value_and_gradient(robot, unknowns, qq, r, criterion, scale, step=step, **rows_kw,
                                          fixed_information=fixed_information)
        if not np.isfinite(v):
            return 1e3, np.zeros_like(x)
        f = _log_value(criterion, v)
        df = grad / criterion.p if criterion.name == "D" else grad / v
        if v < best["value"]:
            # x * vs can overshoot a limit by rounding (1e-13 deg): check and store the clipped poses.
            qc = np.clip(qq, lim[:, 0], lim[:, 1])
            if feasible(qc):
                best["value"] = v
                improving.append((v, qc))
        return f, df.ravel() * vs

    bounds = list(zip(np.tile(lim[:, 0], m) / vs, np.tile(lim[:, 1], m) / vs))
    constraints = []
    if box is not None:
        lo, hi = box[0] + box_margin, box[1] - box_margin
        n_pts = robot.n_points

        def box_values(x):
            p = robot.positions((x * vs).reshape(m, nj))          # (m, n_pts, 3)
            return np.concatenate([(p - lo).ravel(), (hi - p).ravel()]) / 1000.0

        def box_jacobian(x):
            J = robot.joint_jacobian((x * vs).reshape(m, nj))     # (m, n_pts, 3, nj)
            full = np.zeros((m, n_pts * 3, m, nj))
            full[np.arange(m), :, np.arange(m), :] = J.reshape(m, n_pts * 3, nj)
            full = full.reshape(m * n_pts * 3, m * nj) * vs
            return np.vstack([full, -full]) / 1000.0

        constraints.append({"type": "ineq", "fun": box_values, "jac": box_jacobian})
    if feasibility.keep_out or tracked:
        constraints.append(_clearance_constraint(feasibility, m, nj, vs, station, visible, box_margin))
    x0 = q0.ravel() / vs
    try:
        if constraints:
            res = minimize(objective, x0, jac=True, method="SLSQP", bounds=bounds, constraints=constraints,
                           options={"maxiter": max_iterations, "ftol": ftol})
        else:
            res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                           options={"maxiter": max_iterations, "ftol": ftol, "gtol": 1e-9})
    except (ValueError, np.linalg.LinAlgError) as e:
        return RefinedPoses(q0, start_value, start_value, False, 0, f"optimiser failed: {e}")
    # The optimiser's iterates are not monotone: keep the best feasible point it evaluated.
    q_end = np.clip((res.x * vs).reshape(m, nj), lim[:, 0], lim[:, 1])
    # SLSQP ends on active constraints, slightly outside some: pull each such pose back
    # towards its start until it is feasible (the start is).
    q_opt = q_end.copy()
    for t in (0.99, 0.95, 0.9, 0.75, 0.5, 0.25, 0.0):
        bad = ~feasible_poses(q_end)
        if not np.any(bad):
            break
        q_end[bad] = q0[bad] + t * (q_opt[bad] - q0[bad])
    if feasible(q_end):
        v_end = value_of(q_end)
        if np.isfinite(v_end) and v_end < start_value:
            improving.append((v_end, q_end))
    chosen = robust_best()
    if chosen is not None and chosen[0] < start_value:
        return RefinedPoses(chosen[1], chosen[0], start_value, True, int(res.nit), str(res.message))
    what = "no feasible improvement" if not improving else "no improvement whose prediction holds at the prior"
    return RefinedPoses(q0, start_value, start_value, False, int(res.nit), f"{what} ({res.message})")


def _clearance_constraint(feasibility, m, nj, vs, station, visible, margin, step=1e-4):
    r"""SLSQP inequality :math:`g(q) \ge 0` of the keep-out clearances and, with trackers, the
    incidence and line-of-sight margins of the points each pose shows, [m] and [-];
    Jacobian by forward differences, every pose moved along every joint in one call (pose i's
    values depend on :math:`q_i` alone)."""
    tracked = feasibility.has_trackers

    def per_pose(qq, st, keep):
        parts = []
        geometry = feasibility.geometry(qq)
        if feasibility.keep_out:
            c = feasibility.clearances(qq, geometry)
            if feasibility.workcell is not None:       # the work-cell rows have their own constraint
                c = c[:, 6 * feasibility.robot.n_points:]
            parts.append((c - margin) / 1000.0)
        if tracked:
            inc = feasibility.incidence_margin(qq, st, geometry)
            sight = np.minimum(feasibility.sight_clearance(qq, st, geometry), 1e4) / 1000.0
            parts.append(np.where(keep, inc - 1e-3, 1.0))
            parts.append(np.where(keep, sight - margin / 1000.0, 1.0))
        return np.concatenate(parts, axis=1)                 # (poses, n_g)

    # The poses, then every pose moved along joint 0, 1, ...: stations and points repeated alike.
    st_all = None if station is None else np.tile(station, nj + 1)
    keep_all = None if visible is None else np.tile(visible, (nj + 1, 1))
    h = step * vs[:nj]

    def values(x):
        return per_pose((x * vs).reshape(m, nj), station, visible).ravel()

    def jacobian(x):
        qq = (x * vs).reshape(m, nj)
        moved = np.repeat(qq[None], nj + 1, axis=0)          # (nj + 1, m, nj)
        moved[1 + np.arange(nj), :, np.arange(nj)] += h[:, None]
        g = per_pose(moved.reshape(-1, nj), st_all, keep_all).reshape(nj + 1, m, -1)
        dg = (g[1:] - g[0]) / step                           # (nj, m, n_g)
        n_g = g.shape[2]
        J = np.zeros((m, n_g, m, nj))
        J[np.arange(m), :, np.arange(m), :] = dg.transpose(1, 2, 0)
        return J.reshape(m * n_g, m * nj)

    return {"type": "ineq", "fun": values, "jac": jacobian}
