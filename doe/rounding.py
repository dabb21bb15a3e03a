r"""Exact designs of N measurements from a relaxed design: rounding and exchange.

Efficient rounding (Pukelsheim and Rieder, 1992): on a support of s points,

.. math::
    n_i = \lceil (N - s/2)\, w_i \rceil,

then one measurement at a time is added where :math:`n_j/w_j` is smallest
or removed where :math:`(n_j - 1)/w_j` is largest until :math:`\sum n_i = N`.
An exchange step then moves single measurements between candidates of a
pool while the criterion improves (all moves evaluated at once, best first,
by low-rank updates of one factorisation of M per move).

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


def _rows_of_information(A, rtol=1e-12):
    r"""Rows :math:`F_j` with :math:`F_j^T F_j = A_j` (eigen-decomposition; as many rows as the
    largest rank, zero-padded): array, shape (P, r, n)."""
    ev, U = np.linalg.eigh(np.asarray(A, dtype=float))             # ascending
    keep = ev > rtol * np.maximum(ev[:, -1:], 1e-300)
    r = max(1, int(np.max(np.sum(keep, axis=1))))
    ev, U = np.where(keep, ev, 0.0)[:, -r:], U[:, :, -r:]
    return np.swapaxes(U * np.sqrt(ev)[:, None, :], 1, 2)


def _best_confirmed(criterion, trials, values, limit, tie_rtol, chunk=8):
    """The trial with the best full value among the best by ``values``, as (index, value), or None.

    The trials whose (low-rank) values lie within ``tie_rtol`` (relative) of the best are
    evaluated in full (``trials(idx)`` builds their matrices, (len(idx), n, n)) and the best
    finite full value wins, the lowest index among equal ones; when all of them are singular,
    the next best are taken, in groups doubling from ``chunk``. Only trials below ``limit``
    count."""
    remaining = np.flatnonzero(np.isfinite(values) & (values < limit))
    size = 1
    while remaining.size:
        v = values[remaining]
        v0 = float(np.min(v))
        window = tie_rtol * max(abs(v0), abs(limit) if np.isfinite(limit) else 0.0)
        take = v <= v0 + window
        if np.count_nonzero(take) < size < v.size:
            take[np.argpartition(v, size - 1)[:size]] = True
        group = remaining[take]                                     # in index order
        full = np.asarray(criterion.value(trials(group)), dtype=float)
        full = np.where(full < limit, full, np.inf)
        if np.any(np.isfinite(full)):
            k = int(np.argmin(full))
            return int(group[k]), float(full[k])
        remaining, size = remaining[~take], max(chunk, 2 * size)
    return None


def exchange(A, criterion, counts, *, rows=None, fixed_poses=False, max_moves=500, rtol=1e-10, tie_rtol=1e-6,
             good_enough=None):
    r"""Exchange step on a pool of candidates.

    Each move takes the best of all trial moves: :math:`a_i` measurements of design point i go
    to candidate j (:math:`M - a_i A_i + a_i A_j`; :math:`a_i = 1`, or all the repeats of i
    with ``fixed_poses``), or, with ``fixed_poses``, two poses swap their repeats. The values of
    all trial moves come from one factorisation of M by low-rank updates
    (:meth:`doe.criteria.Criterion.exchanged_values`); the best of them (those within
    ``tie_rtol``) are evaluated in full, which decides between near ties (the first design
    point, then the first candidate, on equal values) and rejects nearly singular matrices
    (the next best are taken then).

    Parameters
    ----------
    A : array, shape (P, n, n)
        :math:`F_j^T F_j` of every pool candidate.
    criterion : doe.criteria.Criterion
    counts : array of int, shape (P,)
        Starting exact design on the pool.
    rows : array, shape (P, r, n), optional
        The rows :math:`F_j` themselves (default: from an eigen-decomposition of A).
    fixed_poses : bool
        Keep the number of distinct poses and their repeat pattern: moves
        replace a pose by a pool candidate with the same repeats, or swap the
        repeats of two poses. Otherwise single measurements move from one
        candidate to any other.
    max_moves : int
    rtol : float
        Relative improvement below which a move is not taken.
    tie_rtol : float
        Relative distance of the low-rank values within which trial moves are compared by
        their full values.
    good_enough : float, optional
        Stop once the value is at most this (no move can gain much more: e.g. within 1e-3
        of the relaxed optimum, below which no exact design goes).

    Returns
    -------
    counts : array of int, shape (P,)
    value : float
    moves : int
    """
    A = np.asarray(A, dtype=float)
    F = _rows_of_information(A) if rows is None else np.asarray(rows, dtype=float)
    counts = np.asarray(counts, dtype=int).copy()
    M = np.einsum("j,jab->ab", counts.astype(float), A)
    value = float(criterion.value(M))
    moves = 0
    while moves < max_moves and not (good_enough is not None and value <= good_enough):
        design = np.flatnonzero(counts > 0)
        a = counts[design].astype(float) if fixed_poses else np.ones(design.size)
        vals = np.array(criterion.exchanged_values(M, F[design], a, F, A_out=A[design], A_in=A), dtype=float)
        if fixed_poses:
            vals[:, design] = np.inf                               # already in the design
        else:
            vals[np.arange(design.size), design] = np.inf
        moves_i, moves_j = np.divmod(np.arange(vals.size), vals.shape[1])
        kinds = np.zeros(vals.size, dtype=int)                     # 0: move, 1: swap
        vals = vals.ravel()
        if fixed_poses and np.unique(counts[design]).size > 1:
            # Swap the repeats of two poses with different counts (full evaluation: few pairs).
            pa, pb = np.meshgrid(design, design, indexing="ij")
            sel = counts[pa] > counts[pb]
            pa, pb = pa[sel], pb[sel]
            delta = (counts[pa] - counts[pb]).astype(float)[:, None, None]
            swap_vals = np.asarray(criterion.value((M[None] - delta * A[pa]) + delta * A[pb]), dtype=float)
            # Stable order after the moves: positions of design points a -> indices into design.
            moves_i = np.concatenate([moves_i, np.searchsorted(design, pa)])
            moves_j = np.concatenate([moves_j, pb])
            kinds = np.concatenate([kinds, np.ones(pa.size, dtype=int)])
            vals = np.concatenate([vals, swap_vals])
        limit = value if np.isfinite(value) else np.inf

        def trials(k):
            i, j = design[moves_i[k]], moves_j[k]
            w = np.where(kinds[k] == 1, (counts[i] - counts[j]).astype(float), a[moves_i[k]])[:, None, None]
            return (M[None] - w * A[i]) + w * A[j]

        found = _best_confirmed(criterion, trials, vals, limit, tie_rtol)
        if found is None:
            break
        k, v_new = found
        if np.isfinite(value) and value - v_new <= rtol * abs(value):
            break
        i, j = design[moves_i[k]], int(moves_j[k])
        if kinds[k] == 1:
            counts[i], counts[j] = counts[j], counts[i]
        elif fixed_poses:
            counts[j], counts[i] = counts[i], 0
        else:
            counts[i] -= 1
            counts[j] += 1
        M = np.einsum("j,jab->ab", counts.astype(float), A)
        value = float(criterion.value(M))
        moves += 1
    return counts, value, moves


def _best_addition(criterion, M, F, A, r, exclude, tie_rtol=1e-6):
    """Candidate j minimising Phi(M + r A_j) among those not excluded (low-rank values, the
    best confirmed by full evaluation), or the largest trace when every trial is singular."""
    vals = np.array(criterion.added_values(M, F, r, A=A), dtype=float)
    vals[exclude] = np.inf
    found = _best_confirmed(criterion, lambda j: M[None] + r * A[j], vals, np.inf, tie_rtol)
    if found is not None:
        return found[0]
    return int(np.argmax(np.where(exclude, -np.inf, np.trace(A, axis1=1, axis2=2))))


def greedy_design(A, criterion, repeats, *, rows=None, distinct=True, regularization=1e-6):
    r"""Forward selection: add, one pose at a time, the candidate that most lowers
    :math:`\Phi(M + r_k A_j + \epsilon I)` (the small :math:`\epsilon` lets the first, singular
    steps be compared).

    Parameters
    ----------
    A : array, shape (P, n, n)
    criterion : doe.criteria.Criterion
    repeats : sequence of int
        Repeats of the poses in the order they are added.
    rows : array, shape (P, r, n), optional
        The rows :math:`F_j` of :math:`A_j = F_j^T F_j` (default: from A).
    distinct : bool
        Whether a candidate may be chosen once only.
    regularization : float
        :math:`\epsilon` relative to the mean diagonal of A.

    Returns
    -------
    counts : array of int, shape (P,)
    """
    A = np.asarray(A, dtype=float)
    F = _rows_of_information(A) if rows is None else np.asarray(rows, dtype=float)
    P, n, _ = A.shape
    eps = regularization * float(np.mean(np.trace(A, axis1=1, axis2=2))) / n
    counts = np.zeros(P, dtype=int)
    M = eps * np.eye(n)
    for r in repeats:
        j = _best_addition(criterion, M, F, A, r, (counts > 0) if distinct else np.zeros(P, bool))
        counts[j] += r
        M = M + r * A[j]
    return counts


def exact_design(F_pool, pool, weights_pool, criterion, N, *, poses=None, max_moves=500, all_starts=False,
                 tolerance=1e-3, greedy_steps=500, relaxed_optimal=False):
    """Exact design of N measurements on a pool of candidates, from relaxed weights.

    Two starts, each improved by :func:`exchange`, the better kept: the
    efficient rounding of the relaxed weights (with m given: the m heaviest
    poses), and a greedy forward selection (which matters when N is close to
    the number of poses the unknowns need, where rounding a spread relaxed
    design leaves M nearly singular).

    With ``relaxed_optimal`` (the weights are the certified relaxed optimum), no exact
    design of N measurements on the candidates is better than the relaxed design with N
    times its information (up to its certificate), so the exchange stops
    once a design is within ``tolerance`` of it (relative efficiency), and the greedy
    start is not made when the rounded one is (large N: efficient rounding loses
    O(support / N)). The greedy start adds at most ``greedy_steps`` groups of measurements
    (N / greedy_steps at a time for larger N, free m).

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
    tolerance : float
        Relative efficiency against the relaxed design at which a design is good enough.
    greedy_steps : int
        Most steps of the greedy start.
    relaxed_optimal : bool
        Whether ``weights_pool`` is the certified relaxed optimum (then ``tolerance`` applies).

    Returns
    -------
    ExactDesign, or list of ExactDesign
    """
    F_pool = np.asarray(F_pool, dtype=float)
    A = _pool_information(F_pool)
    w = np.asarray(weights_pool, dtype=float)
    w = w / w.sum()
    P = w.size
    if poses is None and N >= np.count_nonzero(w):
        # Solver noise (weights 1e-7 of a converged conic or first-order design) would get a
        # measurement each from the rounding: weights worth less than half a measurement and
        # below 1e-3 of the largest leave the support first.
        w = np.where((w * N < 0.5) & (w < 1e-3 * w.max()), 0.0, w)
        w = w / w.sum()
    relaxed = float(criterion.value(N * np.einsum("j,jab->ab", w, A)))
    designs = []

    def improve(counts):
        counts, value, moves = exchange(A, criterion, counts, rows=F_pool, fixed_poses=poses is not None,
                                        max_moves=max_moves, good_enough=good_enough)
        keep = np.flatnonzero(counts > 0)
        keep = keep[np.argsort(-counts[keep], kind="stable")]
        ex = ExactDesign(np.asarray(pool)[keep], counts[keep], float(value), moves)
        if not any(set(zip(d.indices, d.repeats)) == set(zip(ex.indices, ex.repeats)) for d in designs):
            designs.append(ex)
        return ex

    good_enough = None
    if relaxed_optimal and np.isfinite(relaxed):
        good_enough = criterion.tolerated_value(relaxed, tolerance)
    if poses is None:
        first = improve(efficient_rounding(w, N))
        if good_enough is None or first.value > good_enough:
            k, extra = divmod(N, greedy_steps) if N > greedy_steps else (1, 0)
            groups = [k + 1] * extra + [k] * (min(N, greedy_steps) - extra)
            improve(greedy_design(A, criterion, groups, rows=F_pool, distinct=False))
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
                j = _best_addition(criterion, M, F_pool, A, r, counts > 0)
                counts[j] = r
                M = M + r * A[j]
        first = improve(counts)
        if good_enough is None or first.value > good_enough:
            improve(greedy_design(A, criterion, pattern, rows=F_pool, distinct=True))
    designs.sort(key=lambda d: d.value)
    return designs if all_starts else designs[0]
