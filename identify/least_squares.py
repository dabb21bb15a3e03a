r"""Gauss-Newton / Levenberg-Marquardt steps for eq. (13), each a weighted least-squares problem.

One step, on the column-scaled Jacobian :math:`\tilde H = H D^{-1}` (D the column norms):

.. math::
    \min_{z}\; \| r - \tilde H z \|^2 + \lambda \|z\|^2
    \quad\text{s.t.}\quad D\,(lb - x) \le z \le D\,(ub - x), \qquad \delta x = D^{-1} z

i.e. the QP :math:`\min \tfrac12 z^T P z + c^T z` with :math:`P = \tilde H^T \tilde H + \lambda I`,
:math:`c = -\tilde H^T r`. Without finite bounds it is a linear solve; with bounds
it goes to qpsolvers (Clarabel by default) and the active set it finds is then
polished by an exact equality-constrained solve, so that an inactive bound
changes nothing and an active one holds exactly.

:func:`build_step` returns the :class:`LeastSquaresStep` (inspectable),
:func:`solve_step` solves it; :func:`solve_joint` iterates all unknowns
together, :func:`solve_two_step` alternates the paper's step 1 (stations and
tool, eq. 19) and step 2 (robot parameters, eq. 22), both linearised exactly.
"""

import contextlib
import os
import sys
import warnings
from dataclasses import dataclass, field

import numpy as np

from model.errors import SolverError, UserError

__all__ = ["LeastSquaresStep", "SolveReport", "NormalEquations", "build_step", "solve_step", "solve_joint",
           "solve_two_step", "check_qp_solver"]


@dataclass(eq=False)
class LeastSquaresStep:
    r"""One damped, bounded linear least-squares step (column-scaled).

    Attributes
    ----------
    P : array, shape (n_c, n_c)
        :math:`\tilde H^T \tilde H + \lambda I`.
    c : array, shape (n_c,)
        :math:`-\tilde H^T r`.
    lb, ub : array, shape (n_c,)
        Bounds on the scaled step z (``-inf``/``inf`` when unbounded).
    scale : array, shape (n_c,)
        Column norms D; the step in x units is ``z / scale``.
    columns : array of int, shape (n_c,)
        Which entries of x the step moves.
    damping : float
        :math:`\lambda`.
    """

    P: np.ndarray
    c: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    scale: np.ndarray
    columns: np.ndarray
    damping: float = 0.0

    @property
    def bounded(self):
        return bool(np.any(np.isfinite(self.lb)) or np.any(np.isfinite(self.ub)))


@dataclass
class SolveReport:
    """What an iteration did: cost [whitened sum of squares], iterations, convergence."""

    cost: float
    iterations: int
    converged: bool
    step1_iterations: int = 0
    step2_iterations: int = 0
    history: list = field(default_factory=list)
    normal: object = None   # NormalEquations at the returned estimate


def check_qp_solver(name):
    """Raise :class:`UserError` unless ``name`` is an installed qpsolvers backend."""
    try:
        import qpsolvers
    except ImportError as e:  # pragma: no cover - qpsolvers is a dependency
        raise UserError("qpsolvers is not installed: pip install qpsolvers[clarabel]") from e
    if name not in qpsolvers.available_solvers:
        raise UserError(f"--qp-solver {name!r} is not available; installed qpsolvers backends: "
                        f"{', '.join(qpsolvers.available_solvers) or 'none'}; to get it: "
                        f"pip install qpsolvers[{name}]")


@dataclass(eq=False)
class NormalEquations:
    r"""Normal equations of the whitened linearisation.

    :math:`N = H^T H`, :math:`g = H^T r`, cost :math:`|r|^2` (whitened sum of squares).
    """

    N: np.ndarray
    g: np.ndarray
    cost: float

    @classmethod
    def from_linearization(cls, r, H):
        # einsum rather than BLAS: steady on busy machines where threaded GEMM stalls.
        return cls(np.einsum("ri,rj->ij", H, H), np.einsum("ri,r->i", H, r), float(r @ r))


def build_step(normal, columns, x, lower, upper, damping=0.0, scale=None):
    r"""Assemble the step QP at the current point.

    Parameters
    ----------
    normal : NormalEquations
        Of the whitened residual r and Jacobian H at the current point.
    columns : array of int
        Unknowns moved by this step (the others held).
    x : array, shape (n_x,)
        Current point, for the bounds (only robot deviations are bounded).
    lower, upper : array, shape (n_x,)
    damping : float
        Levenberg-Marquardt :math:`\lambda` (relative to the unit scaled diagonal).
    scale : array, optional
        Column norms; from ``normal`` when not given.
    """
    columns = np.asarray(columns, dtype=int)
    Nc = normal.N[np.ix_(columns, columns)]
    if scale is None:
        scale = np.sqrt(np.clip(np.diag(Nc), 0.0, None))
        scale[scale == 0] = 1.0
    P = Nc / np.outer(scale, scale)
    if damping:
        P[np.diag_indices_from(P)] += damping
    c = -normal.g[columns] / scale
    lb = (lower[columns] - x[columns]) * scale
    ub = (upper[columns] - x[columns]) * scale
    return LeastSquaresStep(P, c, lb, ub, scale, columns, damping)


@contextlib.contextmanager
def _quiet_backend():
    """Keep a backend's banner off our stdout (some print from C) and its warnings off stderr."""
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
        saved = os.dup(fd)
    except (AttributeError, OSError, ValueError):
        saved = None
    try:
        if saved is not None:
            with open(os.devnull, "w") as devnull:
                os.dup2(devnull.fileno(), fd)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        if saved is not None:
            os.dup2(saved, fd)
            os.close(saved)


def _solve_linear(P, b):
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(P, b, rcond=None)[0]
    return np.linalg.solve(L.T, np.linalg.solve(L, b))


def _polish(step, z0, max_rounds=20, tol=1e-9):
    """Exact solution of the box QP from the active set suggested by ``z0`` (primal-dual active set)."""
    P, c, lb, ub = step.P, step.c, step.lb, step.ub
    n = c.size
    span = np.maximum(1.0, np.abs(z0))
    at_lo = np.isfinite(lb) & (z0 <= lb + tol * span)
    at_hi = np.isfinite(ub) & (z0 >= ub - tol * span) & ~at_lo
    for _ in range(max_rounds):
        z = np.zeros(n)
        z[at_lo] = lb[at_lo]
        z[at_hi] = ub[at_hi]
        free = ~(at_lo | at_hi)
        if free.any():
            rhs = -c[free] - P[np.ix_(free, ~free)] @ z[~free]
            z[free] = _solve_linear(P[np.ix_(free, free)], rhs)
        grad = P @ z + c
        gscale = tol * (1.0 + np.abs(c))
        wrong_lo = at_lo & (grad < -gscale)    # wants to move up, away from the lower bound
        wrong_hi = at_hi & (grad > gscale)     # wants to move down, away from the upper bound
        viol_lo = free & (z < lb - tol * np.maximum(1.0, np.abs(lb)))
        viol_hi = free & (z > ub + tol * np.maximum(1.0, np.abs(ub)))
        if not (wrong_lo.any() or wrong_hi.any() or viol_lo.any() or viol_hi.any()):
            return np.clip(z, lb, ub), at_lo | at_hi
        at_lo = (at_lo & ~wrong_lo) | viol_lo
        at_hi = (at_hi & ~wrong_hi) | viol_hi
    return None, None


def solve_step(step, qp_solver="clarabel"):
    """Solve a :class:`LeastSquaresStep`.

    Returns
    -------
    dx : array, shape (n_c,)
        The step in x units (for ``step.columns``).
    active : array of bool, shape (n_c,)
        Entries held on a bound by this step.
    """
    if not step.bounded:
        z = _solve_linear(step.P, -step.c)
        return z / step.scale, np.zeros(z.size, dtype=bool)
    # Cheap exact answer first: the unbounded step, when it is feasible.
    z = _solve_linear(step.P, -step.c)
    if np.all(z >= step.lb) and np.all(z <= step.ub):
        return z / step.scale, np.zeros(z.size, dtype=bool)
    check_qp_solver(qp_solver)
    import qpsolvers
    from scipy import sparse

    lb = np.where(np.isfinite(step.lb), step.lb, -np.inf)
    ub = np.where(np.isfinite(step.ub), step.ub, np.inf)
    try:
        with _quiet_backend():
            z0 = qpsolvers.solve_qp(sparse.csc_matrix(step.P), step.c, lb=lb, ub=ub, solver=qp_solver,
                                    verbose=False)
    except Exception as e:  # backend failures, in our words
        raise SolverError(f"QP solver {qp_solver!r} failed on a bounded least-squares step: {e}") from e
    if z0 is None:
        raise SolverError(f"QP solver {qp_solver!r} found no solution of a bounded least-squares step")
    z, active = _polish(step, np.asarray(z0, dtype=float))
    if z is None:  # active-set polish did not settle: keep the backend's answer
        z = np.clip(np.asarray(z0, dtype=float), step.lb, step.ub)
        active = (z <= step.lb) | (z >= step.ub)
    return z / step.scale, active


def _predicted_reduction(normal, columns, dx):
    """:math:`|r|^2 - |r - H\\,dx|^2 = 2 g^T dx - dx^T N dx` of the linear model."""
    return float(2.0 * (normal.g[columns] @ dx) - dx @ normal.N[np.ix_(columns, columns)] @ dx)


def _converged(pred, cost, n_obs, tolerance):
    floor = n_obs * 1e-10   # whitened residuals of 1e-5 (1e-5 mm with unit weights): numerically zero
    return pred <= tolerance * max(cost, floor)


def _lm_step(problem, estimate, normal, columns, x, qp_solver, damping, max_damping=1e12):
    """One accepted Levenberg-Marquardt step on ``columns``; returns (estimate, cost, damping, moved)."""
    cost = normal.cost
    scale = np.sqrt(np.clip(np.diag(normal.N)[columns], 0.0, None))
    scale[scale == 0] = 1.0
    while True:
        step = build_step(normal, columns, x, problem.lower, problem.upper, damping, scale)
        dx, _ = solve_step(step, qp_solver)
        full = np.zeros(problem.unknowns.size)
        full[columns] = dx
        trial = problem.retract(estimate, full)
        trial_cost = problem.cost(trial)
        pred = _predicted_reduction(normal, columns, dx)
        if trial_cost < cost or (pred <= 0.0 and trial_cost <= cost):
            rho = (cost - trial_cost) / pred if pred > 0 else 1.0
            if damping and rho > 0.75:
                damping = damping / 10.0 if damping > 1e-9 else 0.0
            return trial, trial_cost, damping, True
        if damping >= max_damping:
            return estimate, cost, damping, False
        damping = max(1e-6, damping * 10.0)


def solve_joint(problem, estimate, *, columns=None, max_iterations=100, tolerance=1e-10,
                qp_solver="clarabel", roundoff=1e-6):
    """Gauss-Newton / Levenberg-Marquardt on all ``columns`` of x together (default all).

    Converged when the undamped (bounded) Gauss-Newton step predicts a relative
    cost reduction below ``tolerance``.

    Returns
    -------
    estimate : Estimate
    report : SolveReport
    r, H : whitened residual and Jacobian at the returned estimate
    """
    n_x = problem.unknowns.size
    columns = np.arange(n_x) if columns is None else np.asarray(columns, dtype=int)
    with_parameters = bool(np.any(columns < problem.unknowns.n_parameters))
    r, H = problem.linearize(estimate, parameters=with_parameters)
    normal = NormalEquations.from_linearization(r, H)
    report = SolveReport(normal.cost, 0, False, normal=normal)
    if columns.size == 0:
        report.converged = True
        return estimate, report, r, H
    damping = 0.0
    for _ in range(max_iterations + 1):
        x = problem.x_vector(estimate)
        step = build_step(normal, columns, x, problem.lower, problem.upper, 0.0)
        dx0, _ = solve_step(step, qp_solver)
        pred0 = _predicted_reduction(normal, columns, dx0)
        if _converged(pred0, normal.cost, problem.n_obs, tolerance):
            report.converged = True
            break
        if report.iterations == max_iterations:
            break
        estimate, _, damping, moved = _lm_step(problem, estimate, normal, columns, x, qp_solver, damping)
        if not moved:  # no step lowers the cost: converged to rounding if the model says so
            report.converged = pred0 <= roundoff * normal.cost
            break
        report.iterations += 1
        r, H = problem.linearize(estimate, parameters=with_parameters)
        normal = NormalEquations.from_linearization(r, H)
        report.history.append(normal.cost)
    report.cost = normal.cost
    report.normal = normal
    return estimate, report, r, H


def solve_two_step(problem, estimate, *, max_iterations=100, tolerance=1e-10, qp_solver="clarabel",
                   roundoff=1e-6, step1_iterations=50):
    r"""The paper's two steps, iterated as separable least squares (variable projection).

    Step 1 (stations and tool points, eq. 19): fitted to convergence for the
    current robot parameters :math:`\pi`. Step 2 (robot parameters, eq. 22): the
    Gauss-Newton step of the *reduced* problem, in which step 1's unknowns n
    follow :math:`\pi` (Kaufman's variable projection):

    .. math::
        S = N_{\pi\pi} - N_{\pi n} N_{nn}^{-1} N_{n\pi}, \quad
        \tilde g = g_\pi - N_{\pi n} N_{nn}^{-1} g_n, \qquad
        \min_{\delta\pi}\ \delta\pi^T S\, \delta\pi - 2 \tilde g^T \delta\pi
        \ \text{s.t.}\ lb \le \pi + \delta\pi \le ub,
        \qquad \delta n = N_{nn}^{-1} (g_n - N_{n\pi} \delta\pi)

    (damped as Levenberg-Marquardt when it does not lower the cost). The plain
    alternation (step 2 with the stations and tool held) converges linearly at
    a rate set by the correlation between the two groups: thousands of
    alternations where the poses are few (a 6-pose kr270 plan); this one
    converges like :func:`solve_joint`, to the same optimum, by the same test.

    Returns
    -------
    estimate, report, r, H : as :func:`solve_joint`; ``report.iterations`` counts step-2 steps
    (each after its step 1), ``step1_iterations`` the Gauss-Newton iterations of all the step 1s,
    ``step2_iterations`` the accepted step-2 steps.
    """
    n_x = problem.unknowns.size
    all_columns = np.arange(n_x)
    params = np.arange(problem.unknowns.n_parameters)
    nuisance = np.arange(problem.unknowns.n_parameters, n_x)
    report = SolveReport(0.0, 0, False)
    damping = 0.0
    for _ in range(max_iterations + 1):
        # step 1: stations and tool for the current robot
        estimate, step1, r, H = solve_joint(problem, estimate, columns=nuisance, max_iterations=step1_iterations,
                                            tolerance=tolerance, qp_solver=qp_solver)
        report.step1_iterations += step1.iterations
        if nuisance.size and params.size:   # solve_joint(columns=nuisance) leaves the robot columns out
            r, H = problem.linearize(estimate)
        normal = NormalEquations.from_linearization(r, H)
        report.history.append(normal.cost)
        x = problem.x_vector(estimate)
        dx0, _ = solve_step(build_step(normal, all_columns, x, problem.lower, problem.upper, 0.0), qp_solver)
        pred0 = _predicted_reduction(normal, all_columns, dx0)
        if _converged(pred0, normal.cost, problem.n_obs, tolerance):
            report.converged = True
            break
        if report.iterations == max_iterations or not params.size:
            break
        # step 2: the reduced Gauss-Newton step on the robot parameters, the nuisance following
        estimate, damping, moved = _reduced_step(problem, estimate, normal, params, nuisance, x, qp_solver,
                                                 damping)
        report.iterations += 1
        report.step2_iterations += int(moved)
        if not moved:
            report.converged = pred0 <= roundoff * normal.cost
            break
    report.cost = normal.cost
    report.normal = normal
    return estimate, report, r, H


def _reduced_step(problem, estimate, normal, params, nuisance, x, qp_solver, damping, max_damping=1e12):
    """One accepted step 2 of :func:`solve_two_step`; returns (estimate, damping, moved)."""
    N, g = normal.N, normal.g
    Nnn = N[np.ix_(nuisance, nuisance)]
    Nnp = N[np.ix_(nuisance, params)]
    try:
        C = np.linalg.cholesky(Nnn)
        A = np.linalg.solve(C.T, np.linalg.solve(C, np.column_stack([Nnp, g[nuisance]])))
    except np.linalg.LinAlgError:
        A = np.linalg.lstsq(Nnn, np.column_stack([Nnp, g[nuisance]]), rcond=None)[0]
    K, kn = A[:, :-1], A[:, -1]                      # N_nn^-1 N_np, N_nn^-1 g_n
    reduced = NormalEquations(np.zeros((x.size, x.size)), np.zeros(x.size), normal.cost)
    reduced.N[np.ix_(params, params)] = N[np.ix_(params, params)] - Nnp.T @ K
    reduced.g[params] = g[params] - Nnp.T @ kn
    scale = np.sqrt(np.clip(np.diag(reduced.N)[params], 0.0, None))
    scale[scale == 0] = 1.0
    while True:
        step = build_step(reduced, params, x, problem.lower, problem.upper, damping, scale)
        dp, _ = solve_step(step, qp_solver)
        full = np.zeros(x.size)
        full[params] = dp
        full[nuisance] = kn - K @ dp
        trial = problem.retract(estimate, full)
        trial_cost = problem.cost(trial)
        pred = _predicted_reduction(normal, np.arange(x.size), full)
        if trial_cost < normal.cost or (pred <= 0.0 and trial_cost <= normal.cost):
            rho = (normal.cost - trial_cost) / pred if pred > 0 else 1.0
            if damping and rho > 0.75:
                damping = damping / 10.0 if damping > 1e-9 else 0.0
            return trial, damping, True
        if damping >= max_damping:
            return estimate, damping, False
        damping = max(1e-6, damping * 10.0)
