r"""The relaxed (approximate) design over candidate poses, certified.

.. math::
    \min_{w \in \Delta_K} \Phi\Big(M(w)\Big), \qquad M(w) = \sum_{i=1}^K w_i F_i^T F_i

For the test-pose criterion (and A) this is L-optimality,
:math:`\Phi = \mathrm{trace}(C^T M(w)^{-1} C)`, solved in cvxpy as the SOCP of
Sagnol (2011),

.. math::
    \min_{Z_i, t_i} \sum_i t_i \quad \text{s.t.} \quad \sum_i F_i^T Z_i = C,\;
    \|Z_i\|_F \le t_i, \qquad w_i = t_i / \textstyle\sum_j t_j,\;
    \Phi^* = (\textstyle\sum_i t_i)^2,

or as the SDP ``matrix_frac(C, M(w))``; D and E are SDPs (``log_det`` of a
matrix bounded by the Schur complement, largest ``t`` with
:math:`S \succeq t I`). Expressions are vectorized over the candidates (one
matrix product, one cone constraint with ``axis``).

:func:`solve_relaxation` ranks all candidates with the multiplicative
algorithm (on all of them, then longer on a shortlist), solves the conic
problem on a working set, checks the equivalence theorem on *all*
candidates, adds the violators and solves again until the certified
efficiency reaches its target. Solver failures (status, exceptions)
fall back to other settings, then SCS, then the first-order design; the
certificate is computed and reported in every case.
"""

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .blas import single_threaded_blas
from .criteria import DCriterion, ECriterion, LCriterion, information
from .first_order import SingularDesignError, multiplicative_design

__all__ = ["RelaxationProblem", "RelaxedDesign", "build_relaxation", "solve_relaxation",
           "solve_relaxation_streamed", "column_scale", "SOLVER_ATTEMPTS"]

#: Conic solver attempts in order: (cvxpy solver name, options).
SOLVER_ATTEMPTS = (
    ("CLARABEL", {}),
    ("CLARABEL", {"equilibrate_enable": False, "max_iter": 400}),
    ("CLARABEL", {"static_regularization_constant": 1e-7, "max_iter": 400,
                  "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}),
    ("SCS", {"eps": 1e-7, "max_iters": 20000}),
)


def column_scale(F):
    r"""Column scale :math:`s_a = 1/\sqrt{\mathrm{mean}_{i,r} F_{ira}^2}` (1 for zero columns).

    Parameters
    ----------
    F : array, shape (K, rows, n), [mm per unit]

    Returns
    -------
    array, shape (n,), [unit per mm]
    """
    F = np.asarray(F, dtype=float)
    rms = np.sqrt(np.mean(F.reshape(-1, F.shape[-1]) ** 2, axis=0))
    return np.where(rms > 0, 1.0 / np.where(rms > 0, rms, 1.0), 1.0)


@dataclass
class RelaxationProblem:
    """A cvxpy problem of the relaxed design, built by :func:`build_relaxation`.

    Attributes
    ----------
    problem : cvxpy.Problem
    formulation : str
        ``"socp"`` or ``"sdp"``.
    criterion : doe.criteria.Criterion
    candidates : array of int
        Indices (into the caller's candidate array) of the problem's candidates.
    variables : dict
        The cvxpy variables by name (``t``, ``Z`` for the SOCP; ``w`` for SDPs).
    """

    problem: object
    formulation: str
    criterion: object
    candidates: np.ndarray
    variables: dict = field(default_factory=dict)
    #: weights below this fraction of the largest are interior-point noise and set to zero
    weight_tolerance: float = 1e-6

    def dual(self):
        """Dual matrix of the LMI (scaled coordinates, padded to n x n), or None (SOCP, D)."""
        con = self.variables.get("lmi")
        if con is None or con.dual_value is None:
            return None
        return np.asarray(con.dual_value, dtype=float)

    def weights(self):
        """Weights on the simplex from the solved problem: array, shape (len(candidates),)."""
        if self.formulation == "socp":
            w = np.asarray(self.variables["t"].value, dtype=float).ravel()
        else:
            w = np.asarray(self.variables["w"].value, dtype=float).ravel()
        w = np.where(np.isfinite(w), w, 0.0)
        w = np.maximum(w, 0.0)
        total = w.sum()
        if total <= 0:
            raise ValueError("the solver returned no positive weight")
        w /= total
        w[w < self.weight_tolerance * w.max()] = 0.0
        return w / w.sum()


def _information_expression(cp, F, w):
    """Vectorized cvxpy expression of sum_i w_i F_i^T F_i (symmetrised)."""
    K, r, n = F.shape
    A = np.einsum("kra,krb->abk", F, F).reshape(n * n, K)
    M = cp.reshape(A @ w, (n, n), order="C")
    return (M + M.T) / 2


def build_relaxation(F, criterion, *, candidates=None, formulation=None):
    r"""Build (not solve) the conic problem of the relaxed design on candidates F.

    Parameters
    ----------
    F : array, shape (K, rows, n)
        Column-scaled measurement rows of the candidates.
    criterion : doe.criteria.Criterion
        From :func:`doe.criteria.make_criterion` (same scaled coordinates).
    candidates : array of int, shape (K,), optional
        Indices to remember for these rows (default ``arange(K)``).
    formulation : {"socp", "sdp"}, optional
        For L-type criteria (test-pose, A); default ``"socp"``. D and E are SDPs.

    Returns
    -------
    RelaxationProblem
    """
    import cvxpy as cp

    F = np.asarray(F, dtype=float)
    K, r, n = F.shape
    idx = np.arange(K) if candidates is None else np.asarray(candidates, dtype=int)
    if isinstance(criterion, LCriterion):
        formulation = formulation or "socp"
        C = criterion.C
        k = C.shape[1]
        if formulation == "socp":
            Z = cp.Variable((K * r, k), name="Z")
            t = cp.Variable(K, name="t")
            Zi = cp.reshape(Z, (K, r * k), order="C")       # row i: vec of Z_i (r x k)
            constraints = [F.reshape(K * r, n).T @ Z == C, cp.SOC(t, Zi, axis=1)]
            problem = cp.Problem(cp.Minimize(cp.sum(t)), constraints)
            return RelaxationProblem(problem, "socp", criterion, idx, {"Z": Z, "t": t})
        if formulation != "sdp":
            raise ValueError(f"formulation {formulation!r}: expected 'socp' or 'sdp'")
        w = cp.Variable(K, nonneg=True, name="w")
        M = _information_expression(cp, F, w)
        problem = cp.Problem(cp.Minimize(cp.matrix_frac(C, M)), [cp.sum(w) == 1])
        return RelaxationProblem(problem, "sdp", criterion, idx, {"w": w})

    if formulation not in (None, "sdp"):
        raise ValueError(f"criterion {criterion.name}: only the 'sdp' formulation exists")
    w = cp.Variable(K, nonneg=True, name="w")
    M = _information_expression(cp, F, w)
    p = criterion.p
    if isinstance(criterion, DCriterion):
        if n == p:
            objective = cp.Maximize(cp.log_det(M))
            constraints = [cp.sum(w) == 1]
        else:
            T = cp.Variable((p, p), symmetric=True, name="T")
            block = cp.bmat([[M[:p, :p] - T, M[:p, p:]], [M[p:, :p], M[p:, p:]]])
            objective = cp.Maximize(cp.log_det(T))
            constraints = [cp.sum(w) == 1, (block + block.T) / 2 >> 0]
        variables = {"w": w}
    elif isinstance(criterion, ECriterion):
        tau = cp.Variable(name="tau")
        D2 = np.diag(criterion.s ** 2)
        if n == p:
            block = M - tau * D2
        else:
            block = cp.bmat([[M[:p, :p] - tau * D2, M[:p, p:]], [M[p:, :p], M[p:, p:]]])
        objective = cp.Maximize(tau)
        lmi = (block + block.T) / 2 >> 0
        constraints = [cp.sum(w) == 1, lmi]
        variables = {"w": w, "tau": tau, "lmi": lmi}
    else:
        raise TypeError(f"no conic formulation for criterion {criterion!r}")
    return RelaxationProblem(cp.Problem(objective, constraints), "sdp", criterion, idx, variables)


@dataclass
class RelaxedDesign:
    """A certified relaxed design over K candidates.

    Attributes
    ----------
    weights : array, shape (K,)
        On the simplex; zero off the support.
    value : float
        :math:`\\Phi(M(w))` (scaled coordinates; SPEC units for test-pose, A, E).
    efficiency : float
        Certified lower bound on the efficiency among all designs on the K
        candidates (equivalence theorem): :math:`\\Phi^*/\\Phi` for test-pose and A,
        :math:`(\\det/\\det^*)^{1/p}` for D, :math:`\\lambda_{\\min}/\\lambda^*_{\\min}` for E.
    criterion : str
    status : str
        ``"optimal"`` (conic solution certified to the target), ``"inaccurate"``
        (best conic solution, certificate below target) or ``"first-order"``
        (every conic attempt failed; the multiplicative design).
    solver : str
        The attempt that produced the weights (e.g. ``"CLARABEL"``).
    rounds : int
        Conic solves on growing working sets.
    working_set : array of int
        Candidates of the last conic problem.
    messages : list of str
        Solver trouble met on the way.
    time_s : float
    timings : dict
        Seconds per stage: ``first_order``, ``conic`` (all rounds), ``certificate``.
    """

    weights: np.ndarray
    value: float
    efficiency: float
    criterion: str
    status: str
    solver: str
    rounds: int
    working_set: np.ndarray
    messages: list
    time_s: float
    timings: dict = field(default_factory=dict)
    #: :math:`d_i` of every candidate at the weights (when the solver computed them all)
    sensitivities: np.ndarray = None
    #: passes over every candidate (streamed column generation; 0 when the rows are held)
    passes: int = 0
    #: candidates the weights were solved over (None: all; a held subset in column generation)
    held: np.ndarray = None

    @property
    def support(self):
        """Indices of the candidates with positive weight."""
        return np.flatnonzero(self.weights > 0)


def _solve_conic(F_ws, criterion, working_set, formulation, attempts, messages):
    """Solve on the working set with the attempts in turn; returns (weights_ws, solver) or None."""
    import cvxpy as cp

    for solver, options in attempts:
        if solver not in cp.installed_solvers():
            messages.append(f"{solver} not installed")
            continue
        label = solver + (f"{options}" if options else "")
        try:
            relax = build_relaxation(F_ws, criterion, candidates=working_set, formulation=formulation)
            with warnings.catch_warnings():
                # cvxpy warns of inaccurate solutions; the status is recorded below instead.
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                relax.problem.solve(solver=solver, **options)
        except (cp.error.SolverError, ValueError, ArithmeticError) as e:
            messages.append(f"{label}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            continue
        status = relax.problem.status
        if status not in ("optimal", "optimal_inaccurate"):
            messages.append(f"{label}: status {status}")
            continue
        try:
            w = relax.weights()
        except ValueError as e:
            messages.append(f"{label}: {e}")
            continue
        if status == "optimal_inaccurate":
            messages.append(f"{label}: status optimal_inaccurate (kept; certificate decides)")
        return w, solver, relax.dual()
    return None


def solve_relaxation(F, criterion, *, method="conic", target_efficiency=0.999, working_size=None,
                     add_per_round=None, max_rounds=8, first_order_iterations=20, first_order_drop=1e-2,
                     shortlist=2000, shortlist_iterations=300, stall_tolerance=1e-5, formulation=None,
                     attempts=SOLVER_ATTEMPTS):
    r"""Certified relaxed design: first-order ranking, conic solve on a working set, certificate.

    1. The multiplicative algorithm on all K candidates (``first_order_iterations``)
       ranks them by their sensitivity :math:`d_i`.
    2. It continues on the ``shortlist`` best-ranked (``shortlist_iterations``),
       which ranks them again, far better.
    3. The conic problem is solved on the ``working_size`` best; the
       equivalence theorem is checked on all K; the violators are added (the
       zero-weight candidates leave) and the conic problem solved again, until
       the certified efficiency reaches ``target_efficiency``.

    With ``method="first-order"`` step 3 runs the multiplicative algorithm on
    the working set instead of the conic solver (the same certificate).

    Parameters
    ----------
    F : array, shape (K, rows, n)
        Column-scaled measurement rows of every candidate.
    criterion : doe.criteria.Criterion
    method : {"conic", "first-order"}
    target_efficiency : float
        Certified efficiency at which the working set stops growing.
    working_size : int, optional
        Candidates of each conic problem (default ``max(100, 5 n)`` for test-pose
        and A, ``max(150, 8 n)`` for D and E; at most K).
    add_per_round : int, optional
        Most violators added per round (default ``max(50, 2 n)``).
    max_rounds : int
        Conic solves at most.
    first_order_iterations : int
        Multiplicative iterations on all candidates.
    first_order_drop : float
        Relative weight below which the multiplicative algorithm drops a candidate.
    shortlist : int
        Candidates of the second first-order stage.
    shortlist_iterations : int
        Multiplicative iterations on the shortlist.
    stall_tolerance : float
        Rounds stop when the certified efficiency gains less than this.
    formulation : {"socp", "sdp"}, optional
        For test-pose and A (default SOCP).
    attempts : sequence of (solver, options)
        Conic solver attempts in order (see :data:`SOLVER_ATTEMPTS`).

    Returns
    -------
    RelaxedDesign

    Raises
    ------
    doe.first_order.SingularDesignError
        When no design on the K candidates has a regular information matrix
        (a subset's singular first-order design keeps the previous weights instead).
    """
    if method not in ("conic", "first-order"):
        raise ValueError(f"method {method!r}: expected 'conic' or 'first-order'")
    with single_threaded_blas():
        return _solve(F, criterion, method, target_efficiency, working_size, add_per_round, max_rounds,
                      first_order_iterations, first_order_drop, shortlist, shortlist_iterations,
                      stall_tolerance, formulation, attempts)


def _solve(F, criterion, method, target_efficiency, working_size, add_per_round, max_rounds,
           first_order_iterations, first_order_drop, shortlist, shortlist_iterations, stall_tolerance,
           formulation, attempts):
    t_start = time.perf_counter()
    timings = {"first_order": 0.0, "conic": 0.0, "certificate": 0.0}
    F = np.asarray(F, dtype=float)
    K, r, n = F.shape
    messages = []
    ranking = criterion
    if isinstance(criterion, ECriterion):
        # The E sensitivities follow one eigen-direction: rank with A on the same scale instead.
        C = np.zeros((n, criterion.p))
        C[np.arange(criterion.p), np.arange(criterion.p)] = criterion.s
        ranking = LCriterion(C, "A")

    def certify(w):
        t0 = time.perf_counter()
        M = information(F, w)
        value, eff = float(criterion.value(M)), float(criterion.efficiency(M, F))
        d = criterion.sensitivities(M, F)
        timings["certificate"] += time.perf_counter() - t0
        return M, value, eff, d

    def first_order(idx, w0, iterations, drop, fallback=None):
        """Multiplicative design on candidates idx (all when None); on a subset whose every
        design is singular, the ``fallback`` weights (all K) instead."""
        t0 = time.perf_counter()
        try:
            fo = multiplicative_design(F[idx] if idx is not None else F, ranking, weights=w0,
                                       iterations=iterations, target_efficiency=target_efficiency,
                                       drop_below=drop, check_every=max(10, iterations // 10))
        except SingularDesignError:
            if idx is None:
                raise
            messages.append(f"first-order design on {idx.size} of the {K} candidates: singular "
                            "information matrix; kept the previous design")
            return fallback, None
        finally:
            timings["first_order"] += time.perf_counter() - t0
        w = np.zeros(K)
        if idx is None:
            w[:] = fo.weights
        else:
            w[idx] = fo.weights
        return w, fo

    w, fo = first_order(None, None, first_order_iterations, first_order_drop)
    if K > shortlist and fo.efficiency < target_efficiency:
        short = np.argsort(-fo.sensitivities)[:shortlist]
        w, _ = first_order(short, np.maximum(w[short], 1e-12), shortlist_iterations, 1e-8, fallback=w)
    best_w = w
    best_M, best_value, best_eff, d = certify(best_w)
    best_solver, status = "multiplicative", "first-order"
    rounds = 0
    last_working = np.flatnonzero(best_w > 0)
    if working_size is None:
        # The D and E optima spread over more candidates than the L-optimal one.
        working_size = max(100, 5 * n) if isinstance(criterion, LCriterion) else max(150, 8 * n)
    working_size = min(K, working_size)
    add_per_round = add_per_round or max(50, 2 * n)
    if method == "conic" or best_eff < target_efficiency:
        heavy = np.argsort(-best_w)[:working_size // 2]
        ranked = np.argsort(-d)
        ranked = ranked[~np.isin(ranked, heavy)]
        working = np.union1d(heavy, ranked[:working_size - heavy.size])
        previous_eff = best_eff
        for rounds in range(1, max_rounds + 1):
            last_working = working
            if method == "conic":
                t0 = time.perf_counter()
                solved = _solve_conic(F[working], criterion, working, formulation, attempts, messages)
                timings["conic"] += time.perf_counter() - t0
                if solved is None:
                    break
                w_ws, solver, Z = solved
                if Z is not None and isinstance(criterion, ECriterion):
                    criterion = criterion.with_dual(Z)
                w = np.zeros(K)
                w[working] = w_ws
            else:
                w, _ = first_order(working, np.maximum(best_w[working], 1e-6 / working.size),
                                   5 * shortlist_iterations, 1e-8, fallback=best_w)
                solver = "multiplicative"
            M, value, eff, d = certify(w)
            # A conic solution replaces the first-order one unless clearly less efficient.
            if eff > best_eff or (status == "first-order" and method == "conic" and eff >= best_eff - 1e-6):
                best_w, best_value, best_eff, best_solver = w, value, eff, solver
                status = "optimal" if eff >= target_efficiency else (
                    "inaccurate" if method == "conic" else "first-order")
            if eff >= target_efficiency or working.size == K:
                break
            if rounds > 1 and eff < previous_eff + stall_tolerance:
                messages.append(f"round {rounds}: certified efficiency {eff:.6f} no longer improves")
                break
            previous_eff = eff
            outside = np.setdiff1d(np.flatnonzero(d > float(criterion.reference(M))), working)
            if outside.size == 0:
                # No violator outside the working set: the remaining gap is the solver's accuracy.
                what = "conic solution" if method == "conic" else "first-order design"
                messages.append(f"round {rounds}: {what} certified at efficiency {eff:.6f}, below the "
                                f"target {target_efficiency}, with no violating candidate left outside its "
                                "working set")
                break
            add = outside[np.argsort(-d[outside])[:add_per_round]]
            # Column generation with deletion: the support, the largest violators, and the
            # best-ranked of the rest up to the working size (the conic cost grows fast with it).
            keep = np.union1d(np.flatnonzero(w > 0), add)
            ranked = working[np.argsort(-d[working])]
            spare = ranked[~np.isin(ranked, keep)]
            room = max(0, working_size - keep.size)
            working = np.union1d(keep, spare[:room]) if room else keep
        if status == "first-order" and method == "conic":
            # Every conic attempt failed: polish the first-order design on its working set.
            messages.append("conic solver failed; using the multiplicative design")
            w, _ = first_order(last_working, np.maximum(best_w[last_working], 1e-12), 2000, 1e-8,
                               fallback=best_w)
            M, value, eff, d = certify(w)
            if eff >= best_eff:
                best_w, best_value, best_eff = w, value, eff
    else:
        status = "optimal"
    return RelaxedDesign(best_w, best_value, best_eff, criterion.name, status, best_solver, rounds,
                         last_working, messages, time.perf_counter() - t_start, timings)


def solve_relaxation_streamed(rows, criterion, *, method="conic", target_efficiency=0.999, held=20000,
                              add_per_pass=8000, max_passes=6, seed=0, inner_target=0.9998):
    r"""Certified relaxed design over candidates whose rows are computed block by block.

    Column generation: the design is solved (:func:`solve_relaxation`: first-order
    stage, conic solve on a working set, certificate) on a held subset of the
    candidates, a random sample of ``held`` at first; one pass over *every*
    candidate (:meth:`doe.candidate_rows.CandidateRows.sensitivities`) then gives
    :math:`d_i(M)` and the certificate

    .. math:: \mathrm{eff} \ge \Phi_{\mathrm{ref}}(M) / \max_{i \le K} d_i(M)

    (the equivalence theorem over all K); the ``add_per_pass`` largest violators
    :math:`d_i > \Phi_{\mathrm{ref}}` join the held subset and it is solved
    again, until the certificate reaches ``target_efficiency`` (or ``max_passes``).
    Memory: the rows of the held subset and of one block.

    Parameters
    ----------
    rows : doe.candidate_rows.CandidateRows
    criterion : doe.criteria.Criterion
    method : {"conic", "first-order"}
        Of the solves on the held subset.
    target_efficiency : float
        Certificate over every candidate at which it stops.
    held : int
        Candidates of the first held subset (random, ``seed``).
    add_per_pass : int
        Violators added after each pass at most.
    max_passes : int
    inner_target : float
        Certificate on the held subset its solves aim at (above the target, so that the
        solver's accuracy on the subset is not what limits the certificate over all).

    Returns
    -------
    RelaxedDesign
        Weights over all K, the certificate over all K, ``sensitivities`` over all K,
        ``working_set`` the last held subset's working set (indices into all K).
    """
    with single_threaded_blas():
        return _solve_streamed(rows, criterion, method, target_efficiency, held, add_per_pass, max_passes,
                               seed, inner_target)


def _solve_streamed(rows, criterion, method, target_efficiency, held, add_per_pass, max_passes, seed,
                    inner_target):
    t_start = time.perf_counter()
    K = rows.K
    timings = {"first_order": 0.0, "conic": 0.0, "certificate": 0.0, "passes": 0.0}
    messages = []
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(K, size=min(K, held), replace=False))
    F_idx = rows.rows(idx)
    best = None
    rounds = 0
    passes = 0
    for passes in range(1, max_passes + 1):
        rd = solve_relaxation(F_idx, criterion, method=method, target_efficiency=inner_target)
        rounds += rd.rounds
        for key in ("first_order", "conic", "certificate"):
            timings[key] += rd.timings.get(key, 0.0)
        messages += [m for m in rd.messages if m not in messages]
        M = information(F_idx, rd.weights)
        t0 = time.perf_counter()
        blockwise = criterion.blockwise(M, F_idx)
        d = rows.sensitivities(blockwise, M)
        timings["passes"] += time.perf_counter() - t0
        ref = float(blockwise.reference(M))
        dmax = float(np.max(d))
        eff = min(1.0, ref / dmax) if np.isfinite(ref) and dmax > 0 else 0.0
        messages.append(f"pass {passes}: {idx.size} held, certified efficiency {eff:.6f} over all {K}")
        w = np.zeros(K)
        w[idx] = rd.weights
        if best is None or eff > best[2]:
            best = (w, rd, eff, d, idx[rd.working_set], idx)
        if eff >= target_efficiency or idx.size == K:
            break
        outside = np.ones(K, dtype=bool)
        outside[idx] = False
        if not np.any(d[outside] > ref):
            messages.append(f"pass {passes}: certified efficiency {eff:.6f} over all {K} candidates with no "
                            "violator outside the held subset")
            break
        # The largest sensitivities outside, violators first and the nearest to violating after
        # them (they become violators once the design moves).
        outside = np.flatnonzero(outside)
        top = outside[np.argpartition(-d[outside], min(add_per_pass, outside.size) - 1)[:add_per_pass]]
        add = top[np.argsort(-d[top])]
        order = np.argsort(np.concatenate([idx, add]), kind="stable")
        idx = np.concatenate([idx, add])[order]
        F_idx = np.concatenate([F_idx, rows.rows(add)])[order]
    w, rd, eff, d, working, held = best
    status = rd.status
    if status == "optimal" and eff < target_efficiency:
        status = "inaccurate"
    return RelaxedDesign(w, float(rd.value), eff, criterion.name, status, rd.solver, rounds, working,
                         messages, time.perf_counter() - t_start, timings, sensitivities=d, passes=passes,
                         held=held)
