r"""Design of calibration experiments (the paper's Sections 6 and 7.2) as one function.

.. math::
    \min_{q_1..q_m,\ r_1..r_m} \rho_0^2 = \frac{\sigma^2}{n_0} \sum_{q_0}
    \mathrm{trace}\Big(J_0 \Big(\sum_i r_i F_i^T F_i\Big)^{-1} J_0^T\Big),
    \qquad \sum_i r_i = N

Stages: candidates (quasi-random, feasible) -> relaxed design over them
(certified by the equivalence theorem) -> exact design by efficient rounding
and exchange (m free, or m distinct poses with repeats differing by at most
one) -> continuous refinement of the poses in joint space -> comparison with
random plans and the D-optimal plan.
"""

import dataclasses
import math
import time

import numpy as np

from model.errors import IdentifiabilityError, UserError
from model.unknowns import Unknowns

from .blas import single_threaded_blas
from .candidates import feasible, generate_candidates
from .criteria import CRITERIA, condition_number, information, make_criterion
from .information import plan_rho0, test_pose_rows
from .plan import Plan
from .refinement import refine_poses
from .candidate_rows import CandidateRows, rows_in_blocks
from .relaxation import RelaxedDesign, solve_relaxation, solve_relaxation_streamed
from .result import DesignResult
from .rounding import exact_design

__all__ = ["design", "design_at", "DesignSpace", "minimum_poses", "check_candidates", "tradeoff", "smallest_measurements",
           "tradeoff_poses"]


#: Largest N designed (issue 15: N up to 1e5 in seconds; beyond 1e6, repeat a plan).
MAX_MEASUREMENTS = 10 ** 6
#: Distinct poses above which the comparison (D-optimal) plan is not refined.
COMPARISON_REFINE_LIMIT = 24
#: The comparison plan's exchange stops within this D-efficiency of its relaxed optimum.
COMPARISON_TOLERANCE = 1e-2


def _rigid_dof(tool_points):
    """Rigid-body degrees of freedom the points sense: 3 (one point), 5 (collinear), 6."""
    u = np.asarray(tool_points, dtype=float)
    if u.shape[0] < 2:
        return 3
    s = np.linalg.svd(u - u.mean(axis=0), compute_uv=False)
    return 6 if s.size > 1 and s[1] > 1e-9 * max(s[0], 1.0) else 5


def minimum_poses(robot, unknowns):
    r"""Fewest distinct poses that can make M regular, and why.

    Each pose adds at most the tool's rigid-body degrees of freedom (6 for three
    points) to rank(M); with the tool points unknown, the tool's shape
    (3 n_points - 6 for three points or more) is seen once for all poses:

    .. math:: m \ge \lceil (n_x - s) / d \rceil

    Returns
    -------
    m_min : int
    reason : str
    """
    d = _rigid_dof(robot.tool_points)
    shared = 3 * robot.n_points - d if unknowns.point_indices else 0
    m_min = max(1, math.ceil((unknowns.size - shared) / d))
    reason = (f"each pose adds at most {d} to the rank of the information matrix (a rigid-body motion "
              f"of the tool)")
    if shared:
        reason += f" and the {robot.n_points}-point tool's shape adds {shared} once"
    reason += f", so the {unknowns.size} unknowns need at least {m_min} distinct pose(s)"
    return m_min, reason


def check_candidates(robot, unknowns, q, F, *, source="the candidates", hint="give more candidate poses",
                     rtol=1e-7):
    r"""Raise :class:`IdentifiabilityError` unless the candidates can identify every unknown.

    .. math:: \mathrm{rank}\, [F_1; \dots; F_K]\, D^{-1} = n_x

    (column-scaled, singular values above ``rtol`` times the largest, as
    :func:`identify.identifiability.rank_report`): the rank of :math:`M(w)` for
    every design with all K candidates weighted, which no design on them exceeds.
    With fewer distinct candidates than :func:`minimum_poses` the message gives
    that count and why; otherwise it names the dependent unknowns
    (:func:`identify.identifiability.require_identifiable`).

    Parameters
    ----------
    robot : model.Robot
    unknowns : model.unknowns.Unknowns
    q : array, shape (K, n_joints), [deg or mm]
        The candidate poses.
    F : array, shape (K, rows, n_x), [mm per unit]
        Their measurement rows (any column scaling).
    source : str
        What gave the candidates, for the message (``--candidates 3``, a file name).
    hint : str
        The remedy, for the message (``raise --candidates``).
    rtol : float
        Relative singular-value threshold; 1e-7 is where ``doe evaluate`` calls a
        plan's M singular (condition 1e14).

    Returns
    -------
    identify.identifiability.RankReport
    """
    from identify.identifiability import rank_report, require_identifiable

    F = np.asarray(F, dtype=float)
    K = F.shape[0]
    H = F.reshape(-1, unknowns.size)
    N = information(F, np.ones(K))
    report = rank_report(H, unknowns.names, rtol=rtol, N=N)
    if report.full_rank:
        return report
    distinct = np.unique(np.asarray(q, dtype=float), axis=0).shape[0]
    m_min, reason = minimum_poses(robot, unknowns)
    if distinct < m_min:
        involved = [n for n, row in zip(unknowns.names, np.abs(report.null_space)) if np.any(row > 1e-6)]
        poses = f"{K} candidate poses" if distinct == K else f"{K} candidate poses ({distinct} distinct)"
        raise IdentifiabilityError(f"{source}: {poses} cannot identify the {unknowns.size} unknowns "
                                   f"(rank {report.rank} of {unknowns.size}): {reason}; {hint}", involved)
    where = f"{source}: the {K} candidate poses"
    require_identifiable(H, unknowns.names, H.shape[0], source=where, rtol=rtol, N=N)
    raise IdentifiabilityError(f"{where} cannot identify every unknown (rank {report.rank} of "
                               f"{unknowns.size}); {hint}", unknowns.names)


def _rows_scaled(robot, q, unknowns, scale=None, station=None, visible=None):
    """Measurement rows of many configurations, computed in blocks: (K, rows, n_x), optionally scaled
    (``station``, ``visible``: see :func:`doe.information.measurement_rows`)."""
    return rows_in_blocks(robot, q, unknowns, scale, station=station, visible=visible)


class DesignSpace:
    """The built design problem: candidates, scaled rows, criteria and their relaxations.

    Parameters
    ----------
    robot : model.Robot
    unknowns : model.unknowns.Unknowns
    candidates : array, shape (K, n_joints), [deg or mm]
        Feasible candidate poses.
    test_poses : array, shape (n_test_poses, n_joints), [deg or mm]
    sigma : float
        Measurement noise std [mm].
    pool_size : int
        Candidates (largest sensitivities at the relaxed optimum) offered to the exchange step,
        besides the relaxed working set.
    spread_size : int
        Candidates drawn at random (``seed``) and offered to the exchange step as well.
    seed : int
    rows : array, shape (K, rows, n_x), [mm per unit], optional
        Unscaled measurement rows of the candidates when already computed
        (:func:`build_design_space`); the space scales them in place.
    feasibility : doe.feasibility.Feasibility, optional
        Constraints the refinement keeps (default: joint limits and work-cell box alone).
    station : int array (K,), optional
        Tracker placement of each candidate (with ``feasibility.trackers``).
    visible : bool array (K, n_points), optional
        The points each candidate shows its tracker.
    memory : int
        Bytes the rows of every candidate may take in memory; beyond, they are computed
        again block by block at every pass over the candidates
        (:class:`doe.candidate_rows.CandidateRows`) and the relaxations are solved by
        column generation (:func:`doe.relaxation.solve_relaxation_streamed`).
    """

    def __init__(self, robot, unknowns, candidates, test_poses, sigma, *, pool_size=300, spread_size=200,
                 seed=0, rows=None, feasibility=None, station=None, visible=None, memory=2 ** 28):
        from .feasibility import Feasibility

        self.robot = robot
        self.unknowns = unknowns
        self.feasibility = Feasibility.build(robot, joint_margin=0.0) if feasibility is None else feasibility
        self.station = None if station is None else np.asarray(station, dtype=int)
        self.visible = None if visible is None else np.asarray(visible, dtype=bool)
        self.q = robot.check_joints(candidates)
        self.test_poses = robot.check_joints(test_poses)
        self.sigma = float(sigma)
        self.pool_size = pool_size
        self.spread_size = spread_size
        self.seed = seed
        self._pools = {}
        self.rows = CandidateRows(robot, unknowns, self.q, rows=rows, memory=memory, seed=seed,
                                  station=self.station, visible=self.visible)
        self.scale = self.rows.scale
        self.J0 = test_pose_rows(robot, self.test_poses, unknowns)
        self._criteria = {}
        self._relaxed = {}
        self.messages = []
        self.m_min, self.m_reason = minimum_poses(robot, unknowns)

    @property
    def K(self):
        return self.q.shape[0]

    @property
    def station_labels(self):
        """Station id of each value of ``station``: the placements this space uses."""
        return self.feasibility.station_ids

    @property
    def prior(self):
        """Geometries of the deviation prior the refined plans' predictions must hold at
        (:class:`doe.robustness.PriorGeometries`, drawn once)."""
        if getattr(self, "_prior", None) is None:
            from .robustness import PriorGeometries

            held = set(self.robot.parameter_names) - set(self.unknowns.parameter_names)
            self._prior = PriorGeometries(self.robot, fix=held)
        return self._prior

    @property
    def F(self):
        """Column-scaled rows of every candidate (K, rows, n_x), when they are held in memory."""
        return self.rows.F

    def criterion(self, name):
        if name not in self._criteria:
            self._criteria[name] = make_criterion(name, n_parameters=self.unknowns.n_parameters,
                                                  scale=self.scale, J0=self.J0,
                                                  n_test_poses=self.test_poses.shape[0])
        return self._criteria[name]

    def relaxed(self, name, method="conic"):
        """The certified relaxed design of criterion ``name`` (cached; the first method asked wins).

        ``method="first-order"`` skips the conic solver (same certificate); it serves the
        comparison plans, whose relaxed weights only seed the exchange.
        """
        if name not in self._relaxed:
            main = next(iter(self._relaxed.values()), None)
            if self.rows.held:
                rd = solve_relaxation(self.F, self.criterion(name), method=method)
            elif method == "first-order" and main is not None and main.held is not None:
                # A comparison plan's seed at column-generation scale: the first-order design
                # on the candidates the main relaxation held (certified over those only).
                sub = solve_relaxation(self.rows.rows(main.held), self.criterion(name), method=method)
                w = np.zeros(self.K)
                w[main.held] = sub.weights
                rd = RelaxedDesign(w, sub.value, sub.efficiency, sub.criterion, sub.status, sub.solver,
                                   sub.rounds, main.held[sub.working_set],
                                   sub.messages + [f"solved over the {main.held.size} candidates held by "
                                                   f"the {main.criterion} relaxation (certificate over them)"],
                                   sub.time_s, sub.timings, held=main.held)
            else:
                rd = solve_relaxation_streamed(self.rows, self.criterion(name), method=method, seed=self.seed)
            # A first-order relaxation only seeds a comparison plan's exchange: its certificate
            # does not qualify any figure reported (the comparison's rho0 is its exact plan's).
            label = f"{name} relaxation" if method != "first-order" else \
                f"{name} relaxation (seed of the {name}-optimal comparison plan only)"
            self.messages += [f"{label}: {m}" for m in dict.fromkeys(rd.messages)]   # once each
            self._relaxed[name] = rd
        return self._relaxed[name]

    def relaxed_rho0(self, N):
        """rho0 [mm] of the relaxed test-pose design for N measurements, and its certificate."""
        rd = self.relaxed("test-pose")
        return self.sigma * math.sqrt(rd.value / N), rd.efficiency

    def _pool(self, name):
        """Candidates offered to the exchange: the relaxed working set and support, the largest
        sensitivities, and a spread sample (the relaxed optimum may sit on extreme poses that
        an exact design of few measurements cannot use alone)."""
        if name not in self._pools:
            rd = self.relaxed(name)
            crit = self.criterion(name)
            d = rd.sensitivities
            if d is None and self.rows.held:
                d = crit.sensitivities(information(self.F, rd.weights), self.F)
            elif d is None:
                d = np.full(self.K, -np.inf)
                d[rd.held] = crit.sensitivities(self.rows.information(rd.weights), self.rows.rows(rd.held))
            top = np.argsort(-d)[:self.pool_size]
            rng = np.random.default_rng(self.seed)
            spread = rng.choice(self.K, size=min(self.K, self.spread_size), replace=False)
            self._pools[name] = np.union1d(np.union1d(rd.working_set, rd.support),
                                           np.union1d(top, spread))
        return self._pools[name]

    def exact(self, name, N, poses=None, all_starts=False, tolerance=1e-3):
        """Exact design(s) on the candidates (rounding or greedy start + exchange, good enough within
        ``tolerance`` of the relaxed optimum): doe.rounding.ExactDesign."""
        pool = self._pool(name)
        rd = self.relaxed(name)
        return exact_design(self.rows.rows(pool), pool, rd.weights[pool], self.criterion(name), N, poses=poses,
                            all_starts=all_starts, relaxed_optimal=True, tolerance=tolerance)

    def rho0(self, q, repeats=None, station=None, visible=None):
        """rho0 [mm] of a :class:`~doe.plan.Plan`, or of poses q (m, n_joints) with repeats (m,)
        (and stations, visible points: :func:`doe.information.measurement_rows`)."""
        if isinstance(q, Plan):
            q, repeats, station, visible = self._plan_rows_args(q)
        return plan_rho0(self.robot, q, repeats, self.unknowns, self.test_poses, self.sigma,
                         station=station, visible=visible)

    def _plan_rows_args(self, plan):
        if not plan.has_stations:
            return plan.q, plan.repeats, None, None
        ids = self.station_labels
        station = np.array([ids.index(s) for s in plan.stations], dtype=int)
        return plan.q, plan.repeats, station, plan.visible(self.robot.n_points)

    def _make_plan(self, q, repeats, indices):
        """Plan of poses q with repeats; with trackers, the stations and points of candidates ``indices``."""
        q = q + 0.0                                                     # + 0.0: no -0 in files
        repeats = np.asarray(repeats).astype(int)
        if not self.feasibility.has_trackers:
            return Plan(q, repeats)
        ids = self.station_labels
        stations = tuple(ids[s] for s in self.station[indices])
        trackers = dict(zip(ids, self.feasibility.trackers))
        return Plan(q, repeats, (), stations, trackers, self.visible[indices].copy())

    def plan(self, name, N, poses=None, refine=True, refine_starts=2, refine_limit=None, tolerance=1e-3):
        """Exact plan of criterion ``name``, refined; returns (Plan, unrefined rho0, refined flag).

        The exact designs of the first ``refine_starts`` starts are refined (local optima of the
        refinement depend on where it starts) and the best refined one is kept; with
        ``refine_limit``, only plans of at most that many distinct poses are. ``tolerance``: see
        :func:`doe.rounding.exact_design`.
        """
        with single_threaded_blas():
            return self._plan(name, N, poses, refine, refine_starts, refine_limit, tolerance)

    def _plan(self, name, N, poses, refine, refine_starts, refine_limit, tolerance):
        designs = self.exact(name, N, poses, all_starts=True, tolerance=tolerance)
        crit = self.criterion(name)
        best = None
        for ex in designs[:max(1, refine_starts) if refine else 1]:
            q = self.q[ex.indices]
            value, refined = ex.value, False
            if refine and (refine_limit is None or ex.indices.size <= refine_limit):
                kw = {}
                if self.station is not None:
                    kw = {"station": self.station[ex.indices], "visible": self.visible[ex.indices]}
                rp = refine_poses(self.robot, self.unknowns, q, ex.repeats, crit, self.scale,
                                  feasibility=self.feasibility, prior=self.prior, **kw)
                if rp.accepted:
                    q, value, refined = rp.q, rp.value, True
            if best is None or value < best[0]:
                best = (value, q, ex, refined)
        _, q, ex, refined = best
        unrefined = self.rho0(self._make_plan(self.q[ex.indices], ex.repeats, ex.indices))
        return self._make_plan(q, ex.repeats, ex.indices), unrefined, refined

    def restricted(self, labels):
        """The same design problem on the candidates of the placements ``labels`` only, with
        station unknowns for those alone (a placement not used has none)."""
        keep = np.isin(np.array(self.station_labels)[self.station], labels)
        ids = tuple(sid for sid in self.station_labels if sid in labels)
        remap = np.array([ids.index(sid) if sid in ids else -1 for sid in self.station_labels])
        u = self.unknowns
        unknowns = Unknowns(u.parameter_names, ids if u.station_ids else (), u.point_indices)
        every = self.feasibility.station_ids
        feasibility = dataclasses.replace(self.feasibility, station_labels=ids,
                                          trackers=self.feasibility.trackers[[every.index(s) for s in ids]])
        sub = DesignSpace(self.robot, unknowns, self.q[keep], self.test_poses, self.sigma,
                          pool_size=self.pool_size, spread_size=self.spread_size, seed=self.seed,
                          feasibility=feasibility, station=remap[self.station[keep]],
                          visible=self.visible[keep])
        sub.messages = list(self.messages)
        return sub

    def random_rho0(self, N, n_plans=100, seed=0):
        """Median rho0 [mm] of ``n_plans`` plans of N candidates drawn uniformly."""
        rng = np.random.default_rng(seed)
        replace = self.K < N
        crit = self.criterion("test-pose")
        group = max(1, min(n_plans, 10 ** 7 // N))              # draws held at once (memory)
        phi = []
        for start in range(0, n_plans, group):
            idx = np.stack([rng.choice(self.K, size=N, replace=replace)
                            for _ in range(min(group, n_plans - start))])
            phi.append(crit.value(_count_information(self.rows, idx)))
        phi = np.concatenate(phi)
        return float(np.median(self.sigma * np.sqrt(phi)))

    def plan_criteria(self, plan):
        """D, A, E of the pi block of M^-1 (SPEC units, sigma = 1) and the condition number of the
        column-scaled M of a plan."""
        q, _, station, visible = self._plan_rows_args(plan)
        F = _rows_scaled(self.robot, q, self.unknowns, self.scale, station=station, visible=visible)
        M = np.einsum("i,ira,irb->ab", plan.repeats.astype(float), F, F)
        return {"D": float(self.criterion("D").spec_value(M)),
                "A": float(self.criterion("A").value(M)),
                "E": float(self.criterion("E").value(M)),
                "condition": condition_number(M)}


def _count_information(rows, idx, block=2048, memory=2 ** 26):
    r"""Information matrices of plans of candidate indices (with repeats): (n_plans, n, n).

    :math:`M_p = \sum_j c_{pj} \tilde F_j^T \tilde F_j` with :math:`c_{pj}` the count of
    candidate j in plan p, from the rows of the candidates used, ``block`` at a time, for as
    many plans at once as their counts fit in ``memory`` bytes (bounded for any N and K).
    """
    n_plans = idx.shape[0]
    n = rows.unknowns.size
    M = np.zeros((n_plans, n, n))
    group = max(1, min(n_plans, memory // (8 * rows.K)))
    for p0 in range(0, n_plans, group):
        counts = np.stack([np.bincount(plan, minlength=rows.K) for plan in idx[p0:p0 + group]])
        used = np.flatnonzero(counts.any(axis=0))
        for start in range(0, used.size, block):
            cols = used[start:start + block]
            F = rows.rows(cols)                                       # (b, r, n)
            A = np.matmul(np.swapaxes(F, 1, 2), F).reshape(cols.size, n * n)
            M[p0:p0 + group] += (counts[:, cols].astype(float) @ A).reshape(-1, n, n)
    return 0.5 * (M + np.swapaxes(M, 1, 2))


def _check_design_inputs(robot, measurements, poses, sigma, criterion):
    if criterion not in CRITERIA:
        raise UserError(f"--criterion {criterion!r}: expected one of {', '.join(CRITERIA)}")
    if int(measurements) != measurements or measurements < 1:
        raise UserError(f"--measurements {measurements}: expected a positive integer N")
    if measurements > MAX_MEASUREMENTS:
        raise UserError(f"--measurements {measurements}: at most {MAX_MEASUREMENTS} (rho0 scales as "
                        f"1/sqrt(N): the plan for {MAX_MEASUREMENTS} repeated "
                        f"{measurements / MAX_MEASUREMENTS:g} times has rho0 / "
                        f"{np.sqrt(measurements / MAX_MEASUREMENTS):.3g})")
    if poses is not None:
        if int(poses) != poses or poses < 1:
            raise UserError(f"--poses {poses}: expected a positive integer M")
        if poses > measurements:
            raise UserError(f"--poses {poses} exceeds --measurements {measurements}: "
                            "M distinct poses need at least M measurements")
    if not (np.isfinite(sigma) and sigma > 0):
        raise UserError(f"--sigma {sigma}: expected a positive noise std in mm")


def _test_poses(robot, test_poses):
    if test_poses is None:
        if robot.test_pose is None:
            raise UserError(f"robot {robot.name} has no test pose: give --test-pose=Q (deg)")
        return robot.test_pose[None, :]
    tp = np.atleast_2d(np.asarray(test_poses, dtype=float))
    if tp.shape[1] != robot.n_joints or tp.shape[0] < 1:
        raise UserError(f"--test-pose: expected {robot.n_joints} joint values per test pose, "
                        f"got shape {tp.shape}")
    if not np.all(np.isfinite(tp)):
        raise UserError("--test-pose: joint values must be finite")
    return tp


def build_design_space(robot, *, test_poses=None, measurements=18, poses=None, sigma=0.01,
                       candidates=10000, seed=0, known=None, fix=(), criterion="test-pose",
                       candidates_source=None, feasibility=None, memory=2 ** 28):
    """Validate the inputs and build the :class:`DesignSpace` (see :func:`design`; ``memory``:
    bytes the rows of every candidate may take, see :class:`DesignSpace`)."""
    from .correctable import check_test_poses
    from .feasibility import Feasibility

    from model.identifiability import check_identifiability
    from model.robot_file import load_robot

    if isinstance(robot, str):
        robot = load_robot(robot)
    _check_design_inputs(robot, measurements, poses, sigma, criterion)
    tp = _test_poses(robot, test_poses)
    check_test_poses(robot, tp)            # as doe evaluate: rho0 of a pose compensation rejects is moot
    if feasibility is None:
        feasibility = Feasibility.build(robot)
    unknowns = Unknowns.build(robot, known=known, fix=fix, station_ids=feasibility.station_ids)
    if unknowns.n_parameters == 0:
        raise UserError("every robot parameter is fixed: nothing to calibrate")
    # The robot's generic identifiability, one station (each further station is the same problem).
    report = check_identifiability(robot, unknowns=Unknowns.build(robot, known=known, fix=fix))
    if not report.full_rank:
        raise IdentifiabilityError(f"no plan can identify the unknowns of robot {robot.name}: "
                                   f"{report.summary()}; fix or declare known some of them "
                                   "(--fix, --known)", [n for c in report.dependent for n, _ in c])
    m_min, reason = minimum_poses(robot, unknowns)
    if poses is not None and poses < m_min:
        raise UserError(f"--poses {poses} is too few: {reason}")
    if measurements < m_min:
        raise UserError(f"--measurements {measurements} is too few: {reason}")
    dropped_message = None
    if isinstance(candidates, (int, np.integer)):
        q = generate_candidates(robot, int(candidates), seed, feasibility=feasibility)
        source, hint = candidates_source or f"--candidates {int(candidates)}", "raise --candidates"
    else:
        q = robot.check_joints(candidates)
        bad = np.flatnonzero(~feasible(robot, q))
        if bad.size:
            raise UserError(f"candidate {bad[0] + 1} is outside the joint limits or puts a reference "
                            "point outside the work-cell box")
        # Within the limits but not the margins, keep-out boxes or sight: left out, and said so.
        ok = feasible(robot, q, feasibility)
        where = candidates_source or "the candidates"
        if not np.any(ok):
            why = feasibility.violation(q[0]) or "no reference point is visible from any tracker"
            raise UserError(f"{where}: no candidate pose is feasible (candidate 1: {why}); "
                            "check --joint-margin, --workcell-margin, keep_out and --tracker")
        if not np.all(ok):
            k = int(np.flatnonzero(~ok)[0])
            why = feasibility.violation(q[k]) or "no reference point is visible from any tracker"
            dropped_message = (f"{int(np.sum(~ok))} of the {q.shape[0]} candidates of {where} left out as "
                               f"infeasible (candidate {k + 1}: {why})")
            q = q[ok]
        source, hint = where, "give more (or more varied) candidate poses"
    if poses is not None and poses > q.shape[0]:
        raise UserError(f"--poses {poses} exceeds the {q.shape[0]} candidate poses")
    q, station, visible = feasibility.expand(q)
    if not feasibility.has_trackers:
        station = visible = None
    if q.shape[0] * 3 * robot.n_points * unknowns.size * 8 <= memory:
        F = _rows_scaled(robot, q, unknowns, station=station, visible=visible)
        check_candidates(robot, unknowns, q, F, source=source, hint=hint)
    else:
        # Too many to hold: the rank of a random sample (a superset's is at least as high), then
        # the space computes the rows block by block.
        F = None
        n_sample = min(q.shape[0], 20000)
        sample = np.sort(np.random.default_rng(seed).choice(q.shape[0], size=n_sample, replace=False))
        check_candidates(robot, unknowns, q[sample],
                         _rows_scaled(robot, q[sample], unknowns,
                                      station=None if station is None else station[sample],
                                      visible=None if visible is None else visible[sample]),
                         source=f"{source} (a random sample of {n_sample} of them)", hint=hint)
    space = DesignSpace(robot, unknowns, q, tp, sigma, seed=seed, rows=F, feasibility=feasibility,
                        station=station, visible=visible, memory=memory)
    if dropped_message:
        space.messages.append(dropped_message)
    return space


def design(robot, *, test_poses=None, measurements=18, poses=None, sigma=0.01, candidates=10000,
           seed=0, known=None, fix=(), criterion="test-pose", refine=True, random_plans=100,
           candidates_source=None, progress=None, feasibility=None):
    r"""Design a calibration plan: the poses that minimise rho0 (or D, A, E) for N measurements.

    .. math::
        \rho_0 = \sigma \sqrt{\tfrac{1}{n_0}\textstyle\sum_{q_0}
        \mathrm{trace}(J_0 M^{-1} J_0^T)}, \qquad M = \sum_i r_i F_i^T F_i

    Parameters
    ----------
    robot : model.Robot or str
        Robot or built-in name / robot file.
    test_poses : array, shape (n_test_poses, n_joints), [deg or mm], optional
        Default the robot file's test pose.
    measurements : int
        N, the number of measurements.
    poses : int, optional
        m distinct poses (repeats differing by at most one); default free.
    sigma : float
        Measurement noise std [mm].
    candidates : int or array, shape (K, n_joints), [deg or mm]
        Number of quasi-random candidates, or the candidates themselves (feasible).
    seed : int
        Seed of the candidates and of the random plans.
    known : sequence of {"base", "tool"}, optional
        Default the robot file's ``known``.
    fix : sequence of str
        Robot parameters held at nominal.
    criterion : {"test-pose", "D", "A", "E"}
    refine : bool
        Refine the chosen poses continuously in joint space.
    random_plans : int
        Random plans behind ``random_rho0``.
    candidates_source : str, optional
        What gave the candidates, for messages (e.g. the candidates file); default
        ``--candidates K`` for a number, "the candidates" for an array.
    progress : model.progress.Progress, optional
        Told the name of each stage as it starts (shown on a terminal).
    feasibility : doe.feasibility.Feasibility, optional
        Joint and work-cell margins, keep-out boxes, tracker placements; default
        :meth:`Feasibility.build(robot) <doe.feasibility.Feasibility.build>` (2 deg / 2 mm
        joint margin, no tracker). With trackers the candidates are (pose, station)
        pairs, so the design assigns the poses to the placements.

    Returns
    -------
    DesignResult

    Raises
    ------
    UserError
        Inputs out of range; a test pose outside the joint limits or near a singularity
        (``test pose k: ...``, as ``doe evaluate``).
    IdentifiabilityError
        Unknowns that no plan (or no plan on these candidates) can identify, named;
        too few distinct candidates, with the number needed.
    """
    with single_threaded_blas():
        return _design(robot, test_poses, measurements, poses, sigma, candidates, seed, known, fix,
                       criterion, refine, random_plans, candidates_source, progress, feasibility)


def _stage(progress, name):
    if progress is not None:
        progress.stage(name)


def _design(robot, test_poses, measurements, poses, sigma, candidates, seed, known, fix, criterion,
            refine, random_plans, candidates_source, progress=None, feasibility=None):
    t0 = time.perf_counter()
    _stage(progress, "candidates")
    space = build_design_space(robot, test_poses=test_poses, measurements=measurements, poses=poses,
                               sigma=sigma, candidates=candidates, seed=seed, known=known, fix=fix,
                               criterion=criterion, candidates_source=candidates_source,
                               feasibility=feasibility)
    timings = {"build": time.perf_counter() - t0}
    space, chosen = _choose_placements(space, criterion, int(measurements), poses, refine, progress)
    return _result(space, int(measurements), poses, criterion, refine, random_plans, seed, t0, timings,
                   chosen=chosen, progress=progress)


def _choose_placements(space, criterion, N, poses, refine=True, progress=None):
    r"""With several tracker placements, which of them to use (test-pose criterion).

    Each placement used brings six station unknowns, so one that costs more than its view
    brings (few poses, a poor view) is better left out. The full set, each placement alone
    and (three or four placements) every set without one are compared by their exact
    designs; the best of them is then refined, as is the full set, and the better refined
    plan decides (refinement can change the order).

    Returns
    -------
    space : DesignSpace
        Of the set chosen (``space`` itself for the full set).
    chosen : (Plan, unrefined rho0, refined) or None
        Its plan for N measurements, when the choice needed it (None: design as usual).
    """
    from itertools import combinations

    labels = space.station_labels
    S = len(labels)
    if S < 2 or space.station is None or criterion != "test-pose":
        return space, None
    subsets = [(sid,) for sid in labels]
    if 3 <= S <= 4:
        subsets += list(combinations(labels, S - 1))
    best, best_value = None, np.inf
    for subset in subsets:
        _stage(progress, f"placements {','.join(subset)}")
        try:
            sub = space.restricted(subset)
            if sub.rows.held:                  # (beyond, the rows are computed block by block)
                check_candidates(space.robot, sub.unknowns, sub.q, sub.F)
            value = sub.exact(criterion, N, poses).value
        except (IdentifiabilityError, UserError):
            continue
        if value < best_value:
            best, best_value = sub, value
    if best is None:
        return space, None
    _stage(progress, "placements: refining the full set and the best subset")
    full_plan = space.plan(criterion, N, poses, refine=refine)
    sub_plan = best.plan(criterion, N, poses, refine=refine)
    if best.rho0(sub_plan[0]) < space.rho0(full_plan[0]):
        best.messages.append(f"tracker placements: {','.join(best.station_labels)} used (rho0 "
                             f"{best.rho0(sub_plan[0]) * 1000:.4g} um against {space.rho0(full_plan[0]) * 1000:.4g} "
                             f"um with {','.join(labels)}: each placement brings six station unknowns)")
        return best, sub_plan
    return space, full_plan


def _result(space, N, poses, criterion, refine, random_plans, seed, t0, timings, chosen=None, progress=None):
    """The design's stages after the build, for N measurements (``chosen``: the plan already
    designed for it, as (Plan, unrefined rho0, refined))."""
    t = time.perf_counter()
    _stage(progress, "relaxed design")
    main = space.relaxed(criterion)
    bound, bound_eff = space.relaxed_rho0(N)
    timings["relaxation"] = time.perf_counter() - t

    t = time.perf_counter()
    _stage(progress, "exact plan and refinement")
    if chosen is not None:
        plan, unrefined, refined = chosen
    else:
        plan, unrefined, refined = space.plan(criterion, N, poses, refine=refine)
    rho0 = space.rho0(plan)
    if (chosen is None and poses is None and criterion == "test-pose" and N <= space._pool(criterion).size
            and (N <= space.unknowns.size or rho0 > 1.01 * bound)):
        # M free: the exchange is a local search that may settle on repeats; N distinct
        # poses is a second start, and the better plan is kept. Needless (and costly: the
        # refinement of N poses) where repeats of the support points are within 1% of the
        # bound, unless the measurements are few (at most the unknowns), where every
        # distinct pose adds rank.
        distinct, unrefined_d, refined_d = space.plan(criterion, N, N, refine=refine, refine_starts=1)
        rho0_d = space.rho0(distinct)
        if rho0_d < rho0:
            plan, unrefined, refined, rho0 = distinct, unrefined_d, refined_d, rho0_d
    timings["plan"] = time.perf_counter() - t

    t = time.perf_counter()
    _stage(progress, "comparison plans")
    if criterion == "D":
        d_plan, d_rho0 = plan, rho0
    else:
        space.relaxed("D", method="first-order")
        # A comparison: its refinement is skipped for plans of many poses (the D optimum spreads
        # over 100+ kr270 poses at large N, and refining them costs more than the design), and
        # its exchange stops within 1% of the relaxed D optimum.
        d_plan, _, _ = space.plan("D", N, poses, refine=refine, refine_starts=1,
                                  refine_limit=COMPARISON_REFINE_LIMIT, tolerance=COMPARISON_TOLERANCE)
        d_rho0 = space.rho0(d_plan)
    rand = space.random_rho0(N, random_plans, seed)
    timings["comparison"] = time.perf_counter() - t
    if not np.isfinite(rho0):
        raise IdentifiabilityError(f"the {N}-measurement plan leaves the unknowns unidentifiable; "
                                   "increase --measurements or --poses")
    return DesignResult(
        plan=plan, rho0=rho0, bound=bound, efficiency=main.efficiency, measurements=N,
        poses=plan.poses, sigma=space.sigma, criterion=criterion, candidates=space.K,
        time_s=time.perf_counter() - t0, random_rho0=rand, d_optimal_rho0=d_rho0,
        unknowns=space.unknowns.names, test_poses=space.test_poses, bound_efficiency=bound_eff,
        unrefined_rho0=unrefined, refined=refined, plan_criteria=space.plan_criteria(plan),
        d_optimal_plan=d_plan, relaxation=main, timings=timings, messages=list(space.messages),
        context=space)


def design_at(result, target, poses=None, refine=True, random_plans=100, progress=None):
    """The result of the same design for the N of :func:`smallest_measurements`'s ``target``,
    with its plan (bound, comparisons and criteria for that N; the space is reused)."""
    space = result.context
    t0 = time.perf_counter() - result.time_s
    chosen = (target["plan"], target["unrefined_rho0"], target["refined"])
    with single_threaded_blas():
        return _result(space, int(target["measurements"]), poses, result.criterion, refine, random_plans,
                       space.seed, t0, dict(result.timings), chosen=chosen, progress=progress)


def tradeoff_poses(N, m_min):
    """m values worth showing for N measurements: the fewest possible and the divisors of N above it."""
    values = {m for m in range(m_min, N + 1) if N % m == 0}
    if m_min <= N:
        values.add(m_min)
    return sorted(values)


def tradeoff(result, m_values=None, refine=True, progress=None):
    """rho0 [mm] against the number of distinct poses m for the result's N (like Table 3).

    Returns
    -------
    list of dict with ``poses`` (m), ``repeats`` (list), ``rho0`` [mm], ``bound`` [mm]

    ``progress`` (:class:`model.progress.Progress`, optional) is told each m as it starts.
    """
    space = result.context
    N = result.measurements
    if m_values is None:
        m_values = tradeoff_poses(N, space.m_min)
    rows = []
    with single_threaded_blas():
        for done, m in enumerate(m_values):
            _stage(progress, f"trade-off m = {m} ({done + 1} of {len(m_values)})")
            plan, _, _ = space.plan(result.criterion, N, m, refine=refine)
            rows.append({"poses": int(m), "repeats": [int(r) for r in plan.repeats],
                         "rho0": space.rho0(plan), "bound": result.bound})
    return rows


def smallest_measurements(result, target_rho0, poses=None, refine=True, max_measurements=100000,
                          progress=None):
    r"""Smallest N whose designed plan reaches ``target_rho0`` [mm].

    rho0 scales as :math:`1/\sqrt{N}`: the first guess is
    :math:`N_0 = \lceil N \,(\rho_0 / \rho_{target})^2 \rceil` from the result's
    plan; plans are then designed (same criterion, m, refinement) for N below
    the guess while they reach the target, or above it (by the same scaling,
    then bisection) until one does.

    Returns
    -------
    dict with ``target``, ``measurements`` (N), ``poses``, ``rho0`` [mm], ``plan``,
    ``unrefined_rho0`` [mm], ``refined``

    ``progress`` (:class:`model.progress.Progress`, optional) is told each N as it starts.
    """
    if not (np.isfinite(target_rho0) and target_rho0 > 0):
        raise UserError(f"--target-rho0 {target_rho0}: expected a positive rho0 in mm")
    space = result.context
    smallest = max(space.m_min, poses or 1)
    guess = math.ceil(result.measurements * (result.rho0 / target_rho0) ** 2 - 1e-9)
    N = max(smallest, guess)
    if N > max_measurements:
        raise UserError(f"--target-rho0 {target_rho0}: needs about {N} measurements, more than "
                        f"{max_measurements}")
    cache = {}

    def rho0_of(n):
        if n not in cache:
            _stage(progress, f"plan for N = {n}")
            with single_threaded_blas():
                plan, unrefined, refined = space.plan(result.criterion, n, poses, refine=refine)
            cache[n] = (plan, space.rho0(plan), unrefined, refined)
        return cache[n][1]

    if rho0_of(N) <= target_rho0:
        while N > smallest and rho0_of(N - 1) <= target_rho0:
            N -= 1
    else:
        failed = N
        while rho0_of(N) > target_rho0:
            failed = N
            # Jump by the 1/sqrt(N) scaling, at least one.
            N = max(N + 1, math.ceil(N * (rho0_of(N) / target_rho0) ** 2 * 0.999))
            if N > max_measurements:
                raise UserError(f"--target-rho0 {target_rho0}: not reached with {max_measurements} "
                                "measurements")
        while N - failed > 1:                  # the jump may overshoot
            mid = (N + failed) // 2
            if rho0_of(mid) <= target_rho0:
                N = mid
            else:
                failed = mid
    plan, rho0, unrefined, refined = cache[N]
    return {"target": float(target_rho0), "measurements": int(N), "poses": plan.poses,
            "rho0": float(rho0), "plan": plan, "unrefined_rho0": unrefined, "refined": refined}
