r"""Candidate poses for design: quasi-random within the joint limits, inside the work cell.

.. math::
    q = q^{\min} + u \odot (q^{\max} - q^{\min}), \quad u \in [0, 1)^{n}\ \text{(scrambled Sobol)},
    \qquad p^{\min} \le p_j(q) \le p^{\max}\ \ \forall j

(the paper's Tables 4 and 5: every reference point in the work-cell box); with a
:class:`~doe.feasibility.Feasibility`, the limits less the joint margin, the box
less its margin, clear of the keep-out boxes, and seen by some tracker.
Or the user's own candidates from a CSV file with columns ``q1..qN``.
"""

import math

import numpy as np

from model.errors import DataFileError, UserError

__all__ = ["generate_candidates", "read_candidates", "feasible"]


def feasible(robot, q, feasibility=None):
    """Within the joint limits and every reference point in the work-cell box: bool array (K,)
    (with ``feasibility``: :meth:`doe.feasibility.Feasibility.admissible`).

    q : array, shape (K, n_joints), [deg or mm]
    """
    q = robot.check_joints(q)
    if feasibility is not None:
        return feasibility.admissible(q)
    return robot.within_limits(q) & robot.within_workcell(q)


def generate_candidates(robot, K, seed=0, *, method="sobol", max_draws=None, feasibility=None):
    """K feasible quasi-random candidate poses.

    Scrambled Sobol (or Halton) points in the box of joint limits, kept when
    every reference point lies in the work cell; drawn in rounds (oversampling
    by the feasible fraction seen so far) until K are feasible.

    Parameters
    ----------
    robot : model.Robot
    K : int
        Number of candidates wanted (>= 1).
    seed : int
        Seed of the scrambling.
    method : {"sobol", "halton"}
    max_draws : int, optional
        Give up after this many draws (default ``max(100 K, 10**6)``).
    feasibility : doe.feasibility.Feasibility, optional
        Margins, keep-out boxes and visibility the candidates must meet.

    Returns
    -------
    array, shape (K, n_joints), [deg or mm]
    """
    from scipy.stats import qmc

    K = int(K)
    if K < 1:
        raise UserError(f"--candidates {K}: expected a positive number of candidate poses")
    lim = robot.joint_limits if feasibility is None else feasibility.joint_limits
    n = robot.n_joints
    if method not in ("sobol", "halton"):
        raise ValueError(f"method {method!r}: expected 'sobol' or 'halton'")
    Engine = qmc.Sobol if method == "sobol" else qmc.Halton
    try:
        engine = Engine(n, scramble=True, rng=np.random.default_rng(seed))
    except TypeError:                      # scipy < 1.15 names it seed
        engine = Engine(n, scramble=True, seed=np.random.default_rng(seed))
    max_draws = max_draws or max(100 * K, 10 ** 6)
    kept, n_kept, drawn, fraction = [], 0, 0, 1.0
    while n_kept < K:
        if drawn >= max_draws:
            what = ("put every reference point inside the work-cell box" if feasibility is None else
                    "meet the margins, the work-cell box and the keep-out boxes"
                    + (" and show a point to a tracker" if feasibility.has_trackers else ""))
            raise UserError(f"robot {robot.name}: only {n_kept} of {drawn} quasi-random poses {what}; "
                            "check the box, the keep-out boxes, the trackers and the joint limits")
        want = (K - n_kept) / max(fraction, 1e-3) * 1.1 + 16
        # Sobol points keep their balance in powers of two.
        m = int(2 ** math.ceil(math.log2(want))) if method == "sobol" else int(want)
        u = engine.random(m)
        q = lim[:, 0] + u * (lim[:, 1] - lim[:, 0])
        ok = np.empty(m, dtype=bool)
        for a in range(0, m, 65536):                 # bounded memory: 10^6 candidates draw 2^21 poses
            qa = q[a:a + 65536]
            ok[a:a + 65536] = robot.within_workcell(qa) if feasibility is None else feasibility.admissible(qa)
        drawn += m
        kept.append(q[ok])
        n_kept += int(ok.sum())
        fraction = max(n_kept / drawn, 1.0 / drawn)
    return np.concatenate(kept)[:K]


def read_candidates(path, robot, units=None):
    """Candidate poses from a CSV file with a header naming ``q1..qN`` (other columns ignored).

    ``#`` lines are comments; ``units`` (:class:`model.units.InputUnits`) converts the joint values
    and checks them for radians first. Every row must be finite, within the joint limits
    and keep every reference point inside the work-cell box; a row that is not
    is an error naming its line.

    Returns
    -------
    array, shape (K, n_joints), [deg or mm]
    """
    from model.joint_table import read_joint_table

    from model.units import InputUnits

    table = read_joint_table(path, robot, "candidates", "candidate pose")
    units = InputUnits() if units is None else units
    q, lines = units.joints_to_spec(table.q, robot), table.lines
    units.check_radians(q, robot, str(path))   # before the limits: radians are "inside" but wrong
    lim = robot.joint_limits
    for k in np.flatnonzero(~robot.within_limits(q)):
        j = int(np.flatnonzero((q[k] < lim[:, 0] - 1e-9) | (q[k] > lim[:, 1] + 1e-9))[0])
        raise DataFileError(path, f"q{j + 1} = {q[k, j]:g} is outside the joint limits "
                                  f"[{lim[j, 0]:g}, {lim[j, 1]:g}]", lines[k])
    for k in np.flatnonzero(~robot.within_workcell(q)):
        raise DataFileError(path, "a reference point of this pose lies outside the work-cell box "
                                  "of the robot file", lines[k])
    return q
