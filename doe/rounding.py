r"""Exact designs of N measurements from a relaxed design: rounding and exchange.

Efficient rounding (Pukelsheim and Rieder, 1992): on a support of s points,

.. math::
    n_i = \lceil (N - s/2)\, w_i \rceil,

then one measurement at a time is added where :math:`n_j/w_j` is smallest
or removed where :math:`(n_j - 1)/w_j` is largest until :math:`\sum n_i = N`.
An exchange step then moves single measurements between candidates of a
pool while the criterion improves (all moves evaluated at once, best first).

With a fixed number m of distinct poses (the paper's k x m strategy #2)
the repeats are :math:`\lfloor N/m \rfloor` or one more, the poses start
from the heaviest relaxed weights and the exchange replaces poses or swaps
their repeats.

All matrices are in the column-scaled coordinates of the criterion.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["ExactDesign", "efficient_rounding", "repeat_pattern", "exchange", "greedy_design", "exact_design"]


@dataclass
class ExactDesign:
    """An exact design on candidate indices.

    Attributes
    ----------
    indices : array of int, shape (m,)
        Candidates (into the caller's candidate array), distinct.
    repeats : array of int, shape (m,)
        Measurements of each, >= 1, summing to N.
    value : float
        Criterion value of :math:`M = \\sum_i r_i F_i^T F_i`.
    moves : int
        Exchange moves made.
    """

    indices: np.ndarray
    repeats: np.ndarray
    value: float
    moves: int = 0

    @property
    def measurements(self):
        return int(np.sum(self.repeats))


def efficient_rounding(weights, N):
    """Efficient rounding of weights on the simplex to N measurements.

    Parameters
    ----------
    weights : array, shape (K,), >= 0, summing to 1
    N : int
        Number of measurements; when N is below the support size, the N
        heaviest points get one measurement each.

    Returns
    -------
    array of int, shape (K,), summing to N
    """
    w = np.asarray(weights, dtype=float)
    support = np.flatnonzero(w > 0)
    n = np.zeros(w.size, dtype=int)
    s = support.size
    if s == 0:
        raise ValueError("weights have an empty support")
    if N < s:
        heaviest = support[np.argsort(-w[support], kind="stable")[:N]]
        n[heaviest] = 1
        return n
    n[support] = np.ceil((N - s / 2.0) * w[support]).astype(int)
    n[support] = np.maximum(n[support], 1)
    ws = w[support]
    while n.sum() < N:
        j = support[np.argmin(n[support] / ws)]
        n[j] += 1
    while n.sum() > N:
        ratio = np.where(n[support] > 1, (n[support] - 1) / ws, -np.inf)
        j = support[np.argmax(ratio)]
        n[j] -= 1
    return n


def repeat_pattern(N, m):
    """Repeats of m distinct poses for N measurements, differing by at most one (largest first)."""
    if m < 1 or m > N:
        raise ValueError(f"cannot spread {N} measurements on {m} distinct poses")
    k, extra = divmod(N, m)
    return np.array([k + 1] * extra + [k] * (m - extra), dtype=int)


def _pool_information(F):
    return np.matmul(np.swapaxes(F, 1, 2), F)            # (P, n, n)


def exchange(A, criterion, counts, *, fixed_poses=False, max_moves=500, rtol=1e-10):
    r"""Exchange step on a pool of candidates.

    Parameters
    ----------
    A : array, shape (P, n, n)
        :math:`F_j^T F_j` of every pool candidate.
    criterion : doe.criteria.Criterion
    counts : array of int, shape (P,)
        Starting exact design on the pool.
    fixed_poses : bool
        Keep the number of distinct poses and their repeat pattern: moves
        replace a pose by a pool candidate with the same repeats, or swap the
        repeats of two poses. Otherwise single measurements move from one
        candidate to any other.
    max_moves : int
    rtol : float
        Relative improvement below which a move is not taken.

    Returns
    -------
    counts : array of int, shape (P,)
    value : float
    moves : int
    """
    counts = np.asarray(counts, dtype=int).copy()
    M = np.einsum("j,jab->ab", counts.astype(float), A)
    value = float(criterion.value(M))
    moves = 0
    P = counts.size
    while moves < max_moves:
        best = (value, None)
        design = np.flatnonzero(counts > 0)
        for i in design:
            if fixed_poses:
                r = counts[i]
                base = M - r * A[i]
                trial = base[None] + r * A
                vals = np.asarray(criterion.value(trial), dtype=float)
                vals[counts > 0] = np.inf                      # already in the design
            else:
                base = M - A[i]
                trial = base[None] + A
                vals = np.asarray(criterion.value(trial), dtype=float)
                vals[i] = np.inf
            j = int(np.argmin(vals))
            if vals[j] < best[0]:
                best = (float(vals[j]), ("move", i, j))
        if fixed_poses and np.unique(counts[design]).size > 1:
            # Swap the repeats of two poses with different counts.
            for a in design:
                for b in design:
                    if counts[a] > counts[b]:
                        delta = counts[a] - counts[b]
                        Mt = M - delta * A[a] + delta * A[b]
                        v = float(criterion.value(Mt))
                        if v < best[0]:
                            best = (v, ("swap", a, b))
        v_new, move = best
        if move is None or not np.isfinite(v_new) or \
                (np.isfinite(value) and value - v_new <= rtol * abs(value)):
            break
        kind, i, j = move
        if kind == "move" and fixed_poses:
            counts[j], counts[i] = counts[i], 0
        elif kind == "move":
            counts[i] -= 1
            counts[j] += 1
        else:
            counts[i], counts[j] = counts[j], counts[i]
        M = np.einsum("j,jab->ab", counts.astype(float), A)
        value = float(criterion.value(M))
        moves += 1
    return counts, value, moves


def greedy_design(A, criterion, repeats, *, distinct=True, regularization=1e-6):
    r"""Forward selection: add, one pose at a time, the candidate that most lowers
    :math:`\Phi(M + r_k A_j + \epsilon I)` (the small :math:`\epsilon` lets the first, singular
    steps be compared).

    Parameters
    ----------
    A : array, shape (P, n, n)
    criterion : doe.criteria.Criterion
    repeats : sequence of int
        Repeats of the poses in the order they are added.
    distinct : bool
        Whether a candidate may be chosen once only.
    regularization : float
        :math:`\epsilon` relative to the mean diagonal of A.

    Returns
    -------
    counts : array of int, shape (P,)
    """
    P, n, _ = A.shape
    eps = regularization * float(np.mean(np.trace(A, axis1=1, axis2=2))) / n
    counts = np.zeros(P, dtype=int)
    M = eps * np.eye(n)
    for r in repeats:
        vals = np.asarray(criterion.value(M[None] + r * A), dtype=float)
        if distinct:
            vals[counts > 0] = np.inf
        j = int(np.argmin(vals)) if np.any(np.isfinite(vals)) else int(np.argmax(np.where(
            counts > 0 if distinct else np.zeros(P, bool), -np.inf, np.trace(A, axis1=1, axis2=2))))
        counts[j] += r
        M = M + r * A[j]
    return counts


def exact_design(F_pool, pool, weights_pool, criterion, N, *, poses=None, max_moves=500, all_starts=False):
    """Exact design of N measurements on a pool of candidates, from relaxed weights.

    Two starts, each improved by :func:`exchange`, the better kept: the
    efficient rounding of the relaxed weights (with m given: the m heaviest
    poses), and a greedy forward selection (which matters when N is close to
    the number of poses the unknowns need, where rounding a spread relaxed
    design leaves M nearly singular).

    Parameters
    ----------
    F_pool : array, shape (P, rows, n)
        Column-scaled measurement rows of the pool candidates.
    pool : array of int, shape (P,)
        Their indices in the full candidate set.
    weights_pool : array, shape (P,)
        Relaxed weights on the pool (the support must lie in the pool).
    criterion : doe.criteria.Criterion
    N : int
        Measurements.
    poses : int, optional
        Distinct poses m (repeats differ by at most one); default free.
    max_moves : int
        Exchange moves per start at most.
    all_starts : bool
        Return the distinct designs of every start, best first, instead of the best.

    Returns
    -------
    ExactDesign, or list of ExactDesign
    """
    A = _pool_information(F_pool)
    w = np.asarray(weights_pool, dtype=float)
    w = w / w.sum()
    P = w.size
    starts = []
    if poses is None:
        starts.append(efficient_rounding(w, N))
        starts.append(greedy_design(A, criterion, [1] * N, distinct=False))
    else:
        pattern = repeat_pattern(N, poses)
        order = np.argsort(-w, kind="stable")
        heaviest = order[:poses][w[order[:poses]] > 0]
        counts = np.zeros(P, dtype=int)
        counts[heaviest] = pattern[:heaviest.size]
        if heaviest.size < poses:
            # Fewer support points than poses: complete greedily.
            M = np.einsum("j,jab->ab", counts.astype(float), A)
            for r in pattern[heaviest.size:]:
                vals = np.asarray(criterion.value(M[None] + r * A), dtype=float)
                vals[counts > 0] = np.inf
                j = int(np.argmin(vals)) if np.any(np.isfinite(vals)) else \
                    int(np.argmax(np.where(counts > 0, -np.inf, np.trace(A, axis1=1, axis2=2))))
                counts[j] = r
                M = M + r * A[j]
        starts.append(counts)
        starts.append(greedy_design(A, criterion, pattern, distinct=True))
    designs = []
    for counts in starts:
        counts, value, moves = exchange(A, criterion, counts, fixed_poses=poses is not None,
                                        max_moves=max_moves)
        keep = np.flatnonzero(counts > 0)
        keep = keep[np.argsort(-counts[keep], kind="stable")]
        ex = ExactDesign(np.asarray(pool)[keep], counts[keep], float(value), moves)
        if not any(set(zip(d.indices, d.repeats)) == set(zip(ex.indices, ex.repeats)) for d in designs):
            designs.append(ex)
    designs.sort(key=lambda d: d.value)
    return designs if all_starts else designs[0]
