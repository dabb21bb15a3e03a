r"""Inverse kinematics of a tool frame, vectorized over targets.

The tool frame ``tool`` (rotation :math:`R_t`, origin :math:`t_t` in F) of robot
configuration q has the pose

.. math:: R(q) = R_F(q)\,R_t, \qquad p(q) = o_F(q) + R_F(q)\,t_t

in the robot base frame. For goals :math:`(R_g, p_g)` the error is
:math:`e = (p_g - p,\; L\,\log(R_g R^T))` (L [mm] makes the rotation rows
comparable with the position rows), and a Levenberg-Marquardt step

.. math:: \Delta q = (A^T A + \lambda\,\overline{\mathrm{diag}}(A^T A)\,I)^{-1} A^T e

with the task Jacobian A [mm/deg] is taken per target, all targets at once;
a step is kept when it lowers :math:`\|e\|` (then :math:`\lambda` shrinks) and
retried with a larger :math:`\lambda` otherwise. With ``position_only`` the rows of
the position alone are matched.

Branches: :func:`branch_solutions` gives one solution per target, chosen by
the joint values of a hint (the solution Newton reaches from them), or, without
hints, by continuity along the program: the first target's solution nearest the
middle of the joint ranges (multi-start), each later target's the one reached
from the previous target's solution. The continuity rule is solved by
fixed-point passes over blocks of consecutive targets (every target of a block
started from the solution before the block, then from its predecessor's
solution of that first pass; the rows up to the first whose solution moved are
settled, the rest start the next block), so each pass is one vectorized solve.
"""

from dataclasses import dataclass, replace

import numpy as np

from .rotations import skew, vector_from_rotation

__all__ = ["ToolFrame", "IKOptions", "IKSolution", "tool_pose", "task_jacobian", "solve_pose",
           "multi_start", "branch_solutions", "wrap_into_limits", "joint_distance"]


@dataclass(frozen=True, eq=False)
class ToolFrame:
    """A tool frame in the flange frame F.

    Attributes
    ----------
    rotation : array, shape (3, 3)
        Its axes in F.
    origin : array, shape (3,), [mm]
        Its origin (the TCP) in F.
    """

    rotation: np.ndarray
    origin: np.ndarray

    @classmethod
    def at(cls, origin, rotation=None):
        """The tool frame with ``origin`` [mm in F] and axes ``rotation`` (default parallel to F)."""
        R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float).reshape(3, 3)
        return cls(R, np.asarray(origin, dtype=float).reshape(3))


@dataclass(frozen=True)
class IKOptions:
    """Tolerances of :func:`solve_pose`.

    Attributes
    ----------
    max_iterations : int
    position_tolerance : float, [mm]
    orientation_tolerance : float, [rad]
    orientation_length : float, [mm]
        L of the module docstring.
    max_step : float, [deg or mm]
        Largest change of one joint in one step (keeps Newton on its branch).
    damping : float
        Initial relative damping :math:`\\lambda`.
    max_damping : float
        A target whose damping grows past this has stalled (no convergence).
    stall_rtol : float
        A target whose kept step lowers the squared error by less than this fraction has
        stalled at a minimum that is not a solution.
    """

    max_iterations: int = 100
    position_tolerance: float = 1e-9
    orientation_tolerance: float = 1e-11
    orientation_length: float = 1000.0
    max_step: float = 20.0
    damping: float = 1e-6
    max_damping: float = 1e8
    stall_rtol: float = 1e-10


#: Multi-start settings: strongly damped at first; 60 iterations: on 200 random kr270 goals the
#: 64-start choice equalled that of 256 starts and 300 iterations.
MULTI_START_OPTIONS = IKOptions(max_iterations=60, damping=1e-2)


@dataclass(frozen=True, eq=False)
class IKSolution:
    """Solutions of :func:`solve_pose` (or :func:`branch_solutions`).

    Attributes
    ----------
    q : array, shape (K, n_joints), [deg or mm]
    converged : array of bool, shape (K,)
        The tolerances were met (and, for :func:`branch_solutions`, q is within the limits).
    position_error : array, shape (K,), [mm]
    orientation_error : array, shape (K,), [deg]
    iterations : array of int, shape (K,)
    """

    q: np.ndarray
    converged: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray


def tool_pose(robot, tool, q):
    """Pose of ``tool`` (a :class:`ToolFrame`) in the robot base frame: R (K, 3, 3), p (K, 3) [mm]."""
    R_F, o_F = robot.flange_pose(q)
    return R_F @ tool.rotation, o_F + R_F @ tool.origin


def task_jacobian(robot, q, tool_origin, position_only, orientation_length, flange_rotation=None):
    r"""Rows :math:`\partial p / \partial q` [mm/deg] and :math:`L\,\partial \theta / \partial q` [mm/deg].

    .. math:: \partial p / \partial q = v_F - [R_F t_t]_\times\,\omega, \qquad
              \partial \theta / \partial q = \omega

    Returns
    -------
    array, shape (K, 3 or 6, n_joints)
    """
    Jf = robot.flange_joint_jacobian(q)
    R = robot.flange_pose(q)[0] if flange_rotation is None else flange_rotation
    r = R @ np.asarray(tool_origin, dtype=float)
    J_p = Jf[:, :3] - skew(r) @ Jf[:, 3:]
    if position_only:
        return J_p
    return np.concatenate([J_p, orientation_length * Jf[:, 3:]], axis=1)


def _errors(robot, tool, q, goal_R, goal_p, position_only, L):
    R_F, o_F = robot.flange_pose(q)
    e_p = goal_p - (o_F + R_F @ tool.origin)
    if position_only:
        return R_F, e_p, np.zeros_like(e_p), e_p
    e_r = vector_from_rotation(goal_R @ np.swapaxes(R_F @ tool.rotation, -1, -2))
    return R_F, e_p, e_r, np.concatenate([e_p, L * e_r], axis=1)


def solve_pose(robot, tool, goal_R, goal_p, start, *, position_only=False, anchor=None, options=None):
    r"""Joints that put ``tool`` at the goal poses, Newton/LM from ``start`` (module docstring).

    Parameters
    ----------
    robot : Robot
    tool : ToolFrame
    goal_R : array, shape (K, 3, 3)
        Goal orientation of the tool frame (ignored with ``position_only``).
    goal_p : array, shape (K, 3), [mm]
    start : array, shape (K, n_joints), [deg or mm]
    position_only : bool
    anchor : array, shape (K, n_joints), [deg or mm], optional
        With ``position_only``, the solution nearest ``anchor`` (least joint change):
        Gauss-Newton projections :math:`q_{k+1} = a + A^+ (e_k + A (q_k - a))`.
    options : IKOptions

    Returns
    -------
    IKSolution
    """
    o = IKOptions() if options is None else options
    L = o.orientation_length
    q = robot.check_joints(start).copy()
    K, n = q.shape
    goal_R = np.asarray(goal_R, dtype=float).reshape(K, 3, 3)
    goal_p = np.asarray(goal_p, dtype=float).reshape(K, 3)
    if anchor is not None:
        anchor = robot.check_joints(anchor)
    R_F, e_p, e_r, e = _errors(robot, tool, q, goal_R, goal_p, position_only, L)
    f = np.einsum("ki,ki->k", e, e)
    lam = np.full(K, o.damping)
    iterations = np.zeros(K, dtype=int)
    stalled = np.zeros(K, dtype=bool)

    def met(e_p, e_r):
        ok = np.linalg.norm(e_p, axis=1) <= o.position_tolerance
        return ok if position_only else ok & (np.linalg.norm(e_r, axis=1) <= o.orientation_tolerance)

    done = met(e_p, e_r)
    for _ in range(o.max_iterations):
        idx = np.flatnonzero(~done & ~stalled)
        if idx.size == 0:
            break
        iterations[idx] += 1
        A = task_jacobian(robot, q[idx], tool.origin, position_only, L, R_F[idx])
        if anchor is not None and position_only:
            b = e[idx] + np.einsum("kij,kj->ki", A, q[idx] - anchor[idx])
            dq = anchor[idx] + np.einsum("kij,kj->ki", np.linalg.pinv(A, rcond=1e-12), b) - q[idx]
        else:
            H = np.swapaxes(A, 1, 2) @ A
            g = np.einsum("kji,kj->ki", A, e[idx])
            scale = np.trace(H, axis1=1, axis2=2) / n
            H = H + (lam[idx] * np.maximum(scale, 1e-300))[:, None, None] * np.eye(n)
            dq = np.linalg.solve(H, g[..., None])[..., 0]
        largest = np.max(np.abs(dq), axis=1)
        dq *= np.minimum(1.0, o.max_step / np.maximum(largest, 1e-300))[:, None]
        trial = q[idx] + dq
        R_t, e_pt, e_rt, e_t = _errors(robot, tool, trial, goal_R[idx], goal_p[idx], position_only, L)
        f_t = np.einsum("ki,ki->k", e_t, e_t)
        keep = (f_t < f[idx]) | met(e_pt, e_rt) | (anchor is not None and position_only)
        k_in = idx[keep]
        # A kept step that no longer lowers the error: a local minimum that is not a solution
        # (an unreachable goal), stop there.
        stalled[k_in] |= (f[k_in] - f_t[keep] <= o.stall_rtol * f[k_in]) & ~met(e_pt[keep], e_rt[keep])
        q[k_in], R_F[k_in], e_p[k_in], e_r[k_in], e[k_in], f[k_in] = (
            trial[keep], R_t[keep], e_pt[keep], e_rt[keep], e_t[keep], f_t[keep])
        lam[k_in] = np.maximum(lam[k_in] * 0.1, 1e-15)
        k_out = idx[~keep]
        lam[k_out] *= 10.0
        stalled[k_out] |= lam[k_out] > o.max_damping
        done[idx] = met(e_p[idx], e_r[idx])
    return IKSolution(q, done, np.linalg.norm(e_p, axis=1), np.degrees(np.linalg.norm(e_r, axis=1)), iterations)


def wrap_into_limits(robot, q, tolerance=1e-9):
    """A revolute joint outside its limits moved by a multiple of 360 deg into them when that fits
    (179.999 -> 180.017 deg is the same pose as -179.983 deg)."""
    q = np.array(q, dtype=float)
    lim = robot.joint_limits
    for j, kind in enumerate(robot.joint_types):
        if kind != "revolute":
            continue
        for shift in (-360.0, 360.0, -720.0, 720.0):
            moved = q[:, j] + shift
            outside = (q[:, j] < lim[j, 0] - tolerance) | (q[:, j] > lim[j, 1] + tolerance)
            fits = (moved >= lim[j, 0] - tolerance) & (moved <= lim[j, 1] + tolerance)
            q[outside & fits, j] = moved[outside & fits]
    return q


def joint_distance(robot, q, reference):
    r"""Distance of joint vectors, each joint in units of its range:
    :math:`\sqrt{\sum_j ((q_j - r_j) / (u_j - l_j))^2}`. Shapes broadcast; last axis the joints."""
    lim = robot.joint_limits
    width = np.maximum(lim[:, 1] - lim[:, 0], 1e-9)
    return np.sqrt(np.sum(((np.asarray(q) - np.asarray(reference)) / width) ** 2, axis=-1))


def _finish(robot, sol):
    """Wrap into the limits; a solution outside them does not count as converged."""
    q = wrap_into_limits(robot, sol.q)
    ok = sol.converged & robot.within_limits(q)
    return IKSolution(q, ok, sol.position_error, sol.orientation_error, sol.iterations)


def multi_start(robot, tool, goal_R, goal_p, reference, *, n_starts=64, seed=0, position_only=False,
                options=MULTI_START_OPTIONS):
    """For each goal, the converged solution within the limits nearest ``reference`` among those
    reached from ``n_starts`` starts (the middle of the joint ranges, ``reference`` and
    uniformly drawn joints, the same for every goal; seeded, so reproducible).

    Parameters
    ----------
    reference : array, shape (K, n_joints), [deg or mm]
        Per goal, the joints the solution should be nearest (:func:`joint_distance`).

    Returns
    -------
    IKSolution (``converged`` False where no start reached a solution within the limits)
    """
    reference = robot.check_joints(reference)
    K, n = reference.shape
    lim = robot.joint_limits
    mid = lim.mean(axis=1)
    draws = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n_starts - 1, n))
    starts = np.concatenate([np.broadcast_to(mid, (K, 1, n)), reference[:, None, :],
                             np.broadcast_to(draws[:n_starts - 2], (K, n_starts - 2, n))], axis=1)
    S = starts.shape[1]
    rep = np.repeat(np.arange(K), S)
    sol = _finish(robot, solve_pose(robot, tool, np.asarray(goal_R)[rep], np.asarray(goal_p)[rep],
                                    starts.reshape(-1, n), position_only=position_only, options=options))
    distance = np.where(sol.converged, joint_distance(robot, sol.q, reference[rep]), np.inf).reshape(K, S)
    best = np.argmin(distance, axis=1) + np.arange(K) * S
    found = np.isfinite(distance.min(axis=1))
    return IKSolution(sol.q[best], found, sol.position_error[best], sol.orientation_error[best],
                      sol.iterations[best])


def branch_solutions(robot, tool, goal_R, goal_p, *, hints=None, position_only=False, options=None,
                     n_starts=64, block=64, stop_on_failure=False):
    """One solution per goal, on the branch the hints or the program's continuity choose
    (module docstring). A goal no start reaches within the limits is not converged.

    Parameters
    ----------
    goal_R : array, shape (K, 3, 3)
    goal_p : array, shape (K, 3), [mm]
    hints : array, shape (K, n_joints), [deg or mm], optional
        Joints near the wanted solution; a goal not reached from its hint gets the
        multi-start solution nearest the hint.
    stop_on_failure : bool
        Return at the first goal that has no solution (the later ones are left unsolved,
        not converged): enough for a caller that refuses the whole program then.
    block : int
        Initial number of consecutive goals of a continuity block (doubled while
        blocks settle whole, else twice the rows that settled; one row at a time,
        a single solve each, when only two settled: a program of unrelated targets).

    Returns
    -------
    IKSolution
    """
    goal_R = np.asarray(goal_R, dtype=float)
    goal_p = np.asarray(goal_p, dtype=float)
    K = goal_p.shape[0]
    n = robot.n_joints

    options = IKOptions() if options is None else options
    # A first pass only predicts: rows it has not solved in a few iterations are solved again.
    predict = replace(options, max_iterations=min(options.max_iterations, 25))

    def solve(rows, starts, o=options):
        return _finish(robot, solve_pose(robot, tool, goal_R[rows], goal_p[rows], starts,
                                         position_only=position_only, options=o))

    def rescue(rows, reference):
        return multi_start(robot, tool, goal_R[rows], goal_p[rows], reference, n_starts=n_starts,
                           position_only=position_only)

    q = np.full((K, n), np.nan)
    ok = np.zeros(K, dtype=bool)
    e_p, e_r, its = np.full(K, np.nan), np.full(K, np.nan), np.zeros(K, dtype=int)

    def store(rows, sol):
        q[rows], ok[rows], e_p[rows], e_r[rows], its[rows] = (
            sol.q, sol.converged, sol.position_error, sol.orientation_error, sol.iterations)

    if hints is not None:
        hints = robot.check_joints(hints)
        rows = np.arange(K)
        store(rows, solve(rows, hints))
        failed = np.flatnonzero(~ok)
        if failed.size and stop_on_failure:
            failed = failed[:1]
        if failed.size:
            store(failed, rescue(failed, hints[failed]))
        return IKSolution(q, ok, e_p, e_r, its)

    mid = robot.joint_limits.mean(axis=1)
    previous = None                 # the solution of the latest solved row before the block
    k = 0
    while k < K:
        if previous is None:        # no solved row yet: the solution nearest mid-range
            row = np.array([k])
            store(row, rescue(row, mid[None, :]))
            previous = q[k].copy() if ok[k] else None
            if stop_on_failure and not ok[k]:
                break
            k += 1
            continue
        rows = np.arange(k, min(k + block, K))
        if rows.size == 1:
            # One row: its start (the solution before it) is final, one solve settles it.
            starts = previous[None, :]
            store(rows, solve(rows, starts))
            if not ok[k]:
                store(rows, rescue(rows, starts))
                if stop_on_failure and not ok[k]:
                    break
            previous = q[k].copy() if ok[k] else previous
            k += 1
            block = 2
            continue
        # Pass 1: every row from the latest solution before the block.
        first = solve(rows, np.tile(previous, (rows.size, 1)), predict)
        # Pass 2: every row from its predecessor's pass-1 solution (a failed row passes its start on).
        starts = _forward_fill(np.concatenate([previous[None, :], np.where(
            first.converged[:-1, None], first.q[:-1], np.nan)]))
        second = solve(rows, starts)
        # Rows up to the first whose solution moved (its start is its predecessor's final solution)
        # are settled; the rest go to the next block, started from there.
        moved = (first.converged != second.converged) | np.any(np.abs(np.where(
            second.converged[:, None], second.q - first.q, 0.0)) > 1e-7, axis=1)
        settled = rows.size if not np.any(moved) else int(np.argmax(moved)) + 1
        failed = np.flatnonzero(~second.converged[:settled])
        if failed.size:
            settled = int(failed[0]) + 1
        done = rows[:settled]
        store(done, IKSolution(second.q[:settled], second.converged[:settled],
                               second.position_error[:settled], second.orientation_error[:settled],
                               second.iterations[:settled]))
        last = done[-1]
        if not ok[last]:
            # A row not reached from its predecessor's solution: the multi-start solution nearest it.
            store(np.array([last]), rescue(np.array([last]), starts[settled - 1][None, :]))
            if stop_on_failure and not ok[last]:
                break
        previous = q[last].copy() if ok[last] else starts[settled - 1].copy()
        k = last + 1
        block = min(2 * block, 512) if settled == rows.size else 1 if settled <= 2 else 2 * settled
    return IKSolution(q, ok, e_p, e_r, its)


def _forward_fill(rows):
    """Each NaN row replaced by the nearest non-NaN row above it (the first row is not NaN)."""
    valid = ~np.isnan(rows[:, 0])
    index = np.where(valid, np.arange(rows.shape[0]), 0)
    np.maximum.accumulate(index, out=index)
    return rows[index]
