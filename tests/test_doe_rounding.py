"""Exact designs: efficient rounding, repeat patterns, exchange, the rank argument."""

import itertools

import numpy as np
import pytest

from doe.criteria import DCriterion, LCriterion, information, make_criterion
from doe.optimal_design import minimum_poses, tradeoff_poses
from doe.rounding import efficient_rounding, exact_design, exchange, repeat_pattern
from model import load_robot
from model.unknowns import Unknowns


def test_efficient_rounding_known_example():
    # Pukelsheim & Rieder (1992): w = (1/2, 1/3, 1/6), N = 5: n_i = ceil((5 - 1.5) w_i) = (2, 2, 1).
    n = efficient_rounding(np.array([1 / 2, 1 / 3, 1 / 6]), 5)
    assert n.tolist() == [2, 2, 1]
    # N = 12 is proportional: (6, 4, 2).
    assert efficient_rounding(np.array([1 / 2, 1 / 3, 1 / 6]), 12).tolist() == [6, 4, 2]


def _is_adams_apportionment(n, w):
    """Adams' divisor method (= efficient rounding, Pukelsheim & Rieder 1992):
    n_i = ceil(lambda w_i) for one lambda, i.e. max_i (n_i - 1) / w_i <= min_j n_j / w_j."""
    s = w > 0
    return np.max((n[s] - 1) / w[s]) <= np.min(n[s] / w[s]) * (1 + 1e-12)


def _best_efficiency_bound(w, N):
    """max over every n >= 1 on the support with sum N of min_i n_i / (N w_i), by enumeration."""
    ws = w[w > 0]
    best = 0.0
    for cut in itertools.combinations(range(1, N), ws.size - 1):
        n = np.diff((0, *cut, N))
        best = max(best, float(np.min(n / (N * ws))))
    return best


@pytest.mark.parametrize("seed", range(5))
def test_efficient_rounding_is_adams_apportionment(seed):
    # Characterisations independent of the algorithm: the result is Adams' apportionment and it
    # attains the largest efficiency bound min_i n_i / (N w_i) of all apportionments (the
    # theorem's optimality), checked by enumeration.  Catches adding a measurement where n/w is
    # largest instead of smallest (argmin -> argmax), or removing at the wrong end.
    rng = np.random.default_rng(seed)
    w = np.zeros(12)
    support = rng.choice(12, 4, replace=False)
    w[support] = rng.dirichlet(np.ones(4))
    for N in range(4, 26):
        n = efficient_rounding(w, N)
        assert n.sum() == N
        assert np.all(n[w == 0] == 0) and np.all(n[support] >= 1)
        assert _is_adams_apportionment(n, w), (N, n, w)
        assert np.min(n[support] / (N * w[support])) == pytest.approx(_best_efficiency_bound(w, N), rel=1e-12)


def test_efficient_rounding_adjustment_loops_on_random_inputs():
    # 2,000 random (w, N) with supports up to 20 enter both adjustment loops; every result must
    # be Adams' apportionment (the mutation argmin -> argmax broke 226 of these).
    rng = np.random.default_rng(7)
    for _ in range(2000):
        s = int(rng.integers(2, 21))
        w = rng.dirichlet(np.full(s, 0.5))
        N = int(rng.integers(s, 6 * s))
        n = efficient_rounding(w, N)
        assert n.sum() == N and np.all(n >= 1)
        assert _is_adams_apportionment(n, w), (N, n, w)


def test_rounding_below_support_size_takes_the_heaviest():
    w = np.array([0.1, 0.4, 0.2, 0.3])
    assert efficient_rounding(w, 2).tolist() == [0, 1, 0, 1]


@pytest.mark.parametrize("N, m, expected", [(18, 5, [4, 4, 4, 3, 3]), (18, 6, [3] * 6),
                                             (18, 18, [1] * 18), (7, 3, [3, 2, 2])])
def test_repeat_pattern_differs_by_at_most_one(N, m, expected):
    r = repeat_pattern(N, m)
    assert r.tolist() == expected
    assert r.sum() == N and r.max() - r.min() <= 1


def test_exchange_finds_the_best_exact_design_by_enumeration():
    # A small pool: enumerate every exact design of N = 3 and compare with rounding + exchange.
    rng = np.random.default_rng(3)
    F = rng.standard_normal((8, 2, 3))
    crit = LCriterion(rng.standard_normal((3, 2)))
    A = np.einsum("kra,krb->kab", F, F)
    best = np.inf
    for combo in itertools.combinations_with_replacement(range(8), 3):
        counts = np.bincount(combo, minlength=8)
        best = min(best, float(crit.value(np.einsum("k,kab->ab", counts.astype(float), A))))
    w = np.full(8, 1 / 8)
    ex = exact_design(F, np.arange(8), w, crit, 3)
    assert ex.measurements == 3
    assert ex.value == pytest.approx(best, rel=1e-9)


def test_exchange_never_worsens_and_keeps_the_pattern():
    rng = np.random.default_rng(4)
    F = rng.standard_normal((40, 3, 4))
    crit = LCriterion(rng.standard_normal((4, 2)))
    A = np.einsum("kra,krb->kab", F, F)
    counts = np.zeros(40, dtype=int)
    counts[[0, 1, 2, 3]] = [3, 3, 2, 2]
    start = float(crit.value(np.einsum("k,kab->ab", counts.astype(float), A)))
    new, value, moves = exchange(A, crit, counts, fixed_poses=True)
    assert value <= start
    assert np.count_nonzero(new) == 4 and sorted(new[new > 0].tolist()) == [2, 2, 3, 3]
    assert value == pytest.approx(float(crit.value(np.einsum("k,kab->ab", new.astype(float), A))))


def test_fixed_poses_design_has_m_distinct_poses():
    rng = np.random.default_rng(5)
    F = rng.standard_normal((50, 3, 4))
    crit = LCriterion(rng.standard_normal((4, 2)))
    w = rng.dirichlet(np.ones(50) * 0.2)
    ex = exact_design(F, np.arange(100, 150), w, crit, 11, poses=4)
    assert ex.indices.size == 4 and np.unique(ex.indices).size == 4
    assert np.all((ex.indices >= 100) & (ex.indices < 150))
    assert sorted(ex.repeats.tolist()) == [2, 3, 3, 3]


def test_rank_argument():
    kr270 = load_robot("kr270")
    m, why = minimum_poses(kr270, Unknowns.build(kr270))
    assert m == 5 and "33 unknowns" in why and "6" in why
    m_known, _ = minimum_poses(kr270, Unknowns.build(kr270, known=("base", "tool")))
    assert m_known == 3                                        # 18 parameters, 6 per pose
    planar = load_robot("planar2r")
    assert minimum_poses(planar, Unknowns.build(planar))[0] == 1


def test_rank_argument_is_tight_for_kr270():
    # 4 poses can never make the 33 x 33 information matrix regular: rank <= 6*4 + 3 = 27.
    kr270 = load_robot("kr270")
    unknowns = Unknowns.build(kr270)
    from doe.candidates import generate_candidates
    from doe.information import measurement_rows

    q = generate_candidates(kr270, 5, seed=0)
    F = measurement_rows(kr270, q, unknowns)
    s = 1 / np.sqrt(np.mean(F.reshape(-1, 33) ** 2, axis=0))
    rank4 = np.linalg.matrix_rank(information(F[:4] * s, np.ones(4)), tol=1e-8 * 4 * 9)
    rank5 = np.linalg.matrix_rank(information(F * s, np.ones(5)), tol=1e-8 * 5 * 9)
    assert rank4 <= 27 and rank5 == 33


def test_tradeoff_poses_for_18_measurements():
    assert tradeoff_poses(18, 5) == [5, 6, 9, 18]
    assert tradeoff_poses(12, 3) == [3, 4, 6, 12]


def _full_trial_values(crit, M, F_out, a, F_in):
    """Phi(M - a_i F_i^T F_i + a_i Phi_j^T Phi_j) recomputed from scratch, one matrix at a time."""
    out = np.empty((F_out.shape[0], F_in.shape[0]))
    for i in range(F_out.shape[0]):
        for j in range(F_in.shape[0]):
            out[i, j] = float(crit.value(M - a[i] * F_out[i].T @ F_out[i] + a[i] * F_in[j].T @ F_in[j]))
    return out


@pytest.mark.parametrize("seed", range(3))
def test_low_rank_trial_values_equal_full_recomputation(seed):
    # The exchange's values of every move (Woodbury on one factorisation of M) against the criterion
    # evaluated on each trial matrix; L (test-pose, A) and D with a nuisance block, weights 1 and r_i.
    rng = np.random.default_rng(seed)
    n, p, rows = 12, 7, 3
    F = rng.standard_normal((30, rows, n)) * np.exp(rng.uniform(-1, 1, n))
    design = rng.choice(30, 8, replace=False)
    a = rng.integers(1, 4, design.size).astype(float)
    M = np.einsum("i,ira,irb->ab", 2 * a, F[design], F[design])          # 2 a_i measurements each
    for crit in (LCriterion(rng.standard_normal((n, 3))), make_criterion("A", n_parameters=p, scale=np.ones(n)),
                 DCriterion(p), DCriterion(n)):
        for weights in (np.ones(design.size), a):
            low = crit.exchanged_values(M, F[design], weights, F)
            full = _full_trial_values(crit, M, F[design], weights, F)
            assert np.all(np.isfinite(full))
            assert low == pytest.approx(full, rel=1e-9), crit.name
        added = crit.added_values(M, F, 2.5)
        direct = [float(crit.value(M + 2.5 * Fj.T @ Fj)) for Fj in F]
        assert added == pytest.approx(direct, rel=1e-9)


def test_low_rank_values_fall_back_where_a_removal_makes_M_singular():
    # Four poses of 3 rows for n = 12: removing any leaves M singular (the update is flagged and
    # the row evaluated in full); adding one of the other three back keeps it singular (inf).
    from doe.criteria import low_rank_exchange

    rng = np.random.default_rng(7)
    F = rng.standard_normal((20, 3, 12))
    M = information(F[:4], np.ones(4))
    crit = LCriterion(rng.standard_normal((12, 2)))
    a = np.ones(4)
    assert not np.any(low_rank_exchange(np.linalg.cholesky(M), F[:4], a, F)[2])
    low = crit.exchanged_values(M, F[:4], a, F)
    full = _full_trial_values(crit, M, F[:4], a, F)
    assert np.array_equal(np.isfinite(low), np.isfinite(full))
    singular = ~np.isfinite(full)
    assert np.array_equal(singular[:, :4], ~np.eye(4, dtype=bool)) and not np.any(singular[:, 4:])
    assert low[~singular] == pytest.approx(full[~singular], rel=1e-9)
    # A singular M itself: every value from the full evaluation.
    M3 = information(F[:3], np.ones(3))
    assert np.array_equal(crit.exchanged_values(M3, F[:2], a[:2], F), _full_trial_values(crit, M3, F[:2], a[:2], F))


def test_rows_of_information_reproduce_the_matrices():
    from doe.rounding import _rows_of_information

    rng = np.random.default_rng(8)
    F = rng.standard_normal((10, 2, 5))
    A = np.einsum("kra,krb->kab", F, F)
    R = _rows_of_information(A)
    assert R.shape[1] == 2
    assert np.einsum("kra,krb->kab", R, R) == pytest.approx(A, abs=1e-12)


class _ForbiddenCorner(LCriterion):
    """An L-criterion whose full value calls every M with M[0, 0] above a limit singular; its
    low-rank exchange values (inherited) know nothing of that."""

    def __init__(self, C, limit):
        super().__init__(C)
        self.limit = limit

    def value(self, M):
        v = np.asarray(super().value(M), dtype=float)
        return np.where(np.asarray(M)[..., 0, 0] > self.limit, np.inf, v)


def test_exchange_confirms_moves_with_the_full_value():
    # Moves into the forbidden corner look best by their low-rank values: the exchange must not
    # take them, and must end where no single move improves the full value.
    rng = np.random.default_rng(9)
    F = rng.standard_normal((9, 2, 4))                        # n >= 2 rows: low-rank values
    F[:3, :, 0] *= 4.0                                        # strong in x_0: the best, forbidden
    A = np.einsum("kra,krb->kab", F, F)
    C = rng.standard_normal((4, 2))
    limit = float(np.sort(A[:, 0, 0])[-4] * 2 + np.sort(A[:, 0, 0])[0])
    crit = _ForbiddenCorner(C, limit)
    ex = exact_design(F, np.arange(9), np.full(9, 1 / 9), crit, 3)
    counts = np.zeros(9)
    counts[ex.indices] = ex.repeats
    M = np.einsum("k,kab->ab", counts, A)
    assert M[0, 0] <= limit and ex.measurements == 3
    assert ex.value == pytest.approx(float(crit.value(M)), rel=1e-12)
    design = np.flatnonzero(counts)
    low = crit.exchanged_values(M, F[design], np.ones(design.size), F)
    full = _full_trial_values(crit, M, F[design], np.ones(design.size), F)
    assert np.min(low) < ex.value                             # a forbidden move looks better ...
    assert np.min(full) >= ex.value * (1 - 1e-10)             # ... and no allowed move is


@pytest.mark.parametrize("fixed_poses", [False, True])
def test_exchange_with_rows_or_matrices_agree(fixed_poses):
    rng = np.random.default_rng(10)
    F = rng.standard_normal((40, 3, 6))
    A = np.einsum("kra,krb->kab", F, F)
    counts = np.zeros(40, dtype=int)
    counts[[0, 1, 2, 3]] = [3, 2, 2, 1]
    for crit in (LCriterion(rng.standard_normal((6, 2))), DCriterion(4)):
        by_rows = exchange(A, crit, counts, rows=F, fixed_poses=fixed_poses)
        by_matrices = exchange(A, crit, counts, fixed_poses=fixed_poses)
        assert np.array_equal(by_rows[0], by_matrices[0])
        assert by_rows[1] == pytest.approx(by_matrices[1], rel=1e-12)
        new = by_rows[0]
        assert by_rows[1] == pytest.approx(float(crit.value(np.einsum("k,kab->ab", new.astype(float), A))),
                                           rel=1e-12)


def _reference_exchange(A, crit, counts, fixed_poses, rtol=1e-10):
    """The exchange rule by definition: every trial matrix evaluated in full, the best improving
    move taken (first design point, then first candidate, on equal values; swaps after moves)."""
    counts = counts.copy()
    while True:
        M = np.einsum("j,jab->ab", counts.astype(float), A)
        value = float(crit.value(M))
        best, move = value, None
        design = np.flatnonzero(counts)
        for i in design:
            w = counts[i] if fixed_poses else 1
            for j in range(A.shape[0]):
                if (fixed_poses and counts[j] > 0) or j == i:
                    continue
                v = float(crit.value((M - w * A[i]) + w * A[j]))
                if v < best:
                    best, move = v, ("move", i, j)
        if fixed_poses:
            for i in design:
                for j in design:
                    if counts[i] > counts[j]:
                        d = counts[i] - counts[j]
                        v = float(crit.value((M - d * A[i]) + d * A[j]))
                        if v < best:
                            best, move = v, ("swap", i, j)
        if move is None or value - best <= rtol * abs(value):
            return counts
        kind, i, j = move
        if kind == "swap":
            counts[i], counts[j] = counts[j], counts[i]
        elif fixed_poses:
            counts[j], counts[i] = counts[i], 0
        else:
            counts[i] -= 1
            counts[j] += 1


@pytest.mark.parametrize("fixed_poses", [False, True])
def test_exchange_makes_the_moves_of_the_definition_ties_included(fixed_poses):
    # Candidates 20..29 repeat 0..9 exactly (equal trial values): the first of equals is taken.
    rng = np.random.default_rng(11)
    F = rng.standard_normal((30, 3, 6))
    F[20:] = F[:10]
    A = np.einsum("kra,krb->kab", F, F)
    counts = np.zeros(30, dtype=int)
    counts[[12, 15, 17, 18]] = [2, 2, 1, 1]
    for crit in (LCriterion(rng.standard_normal((6, 2))), DCriterion(4)):
        new, value, moves = exchange(A, crit, counts, rows=F, fixed_poses=fixed_poses)
        expected = _reference_exchange(A, crit, counts, fixed_poses)
        assert moves > 0 and np.array_equal(new, expected), crit.name


def _full_value(crit, A, counts):
    return float(crit.value(np.einsum("k,kab->ab", counts.astype(float), A)))


@pytest.mark.parametrize("seed", range(6))
def test_fixed_pose_exchange_ends_where_no_move_or_swap_improves(seed):
    # The exchange's stopping rule, checked by full evaluation of every neighbour: no pose of
    # the design replaced by another pool candidate (same repeats), and no two poses swapping
    # their repeats, improves the criterion.  Repeats (3, 2, 2) make swaps matter.  Catches a
    # wrong sign in the swap values (M + delta A_a instead of M - delta A_a) or swaps never tried.
    rng = np.random.default_rng(100 + seed)
    F = rng.standard_normal((9, 2, 3))
    A = np.einsum("kra,krb->kab", F, F)
    crit = LCriterion(rng.standard_normal((3, 2)))
    start = np.zeros(9, dtype=int)
    start[rng.choice(9, 3, replace=False)] = [3, 2, 2]
    counts, value, _ = exchange(A, crit, start, rows=F, fixed_poses=True)
    assert sorted(counts[counts > 0].tolist()) == [2, 2, 3]
    assert value == pytest.approx(_full_value(crit, A, counts), rel=1e-12)
    design = np.flatnonzero(counts)
    for i in design:
        for j in np.flatnonzero(counts == 0):                      # replace pose i by candidate j
            c = counts.copy()
            c[j], c[i] = c[i], 0
            assert _full_value(crit, A, c) >= value * (1 - 1e-9), (i, j)
        for j in design:                                          # swap the repeats of i and j
            c = counts.copy()
            c[i], c[j] = c[j], c[i]
            assert _full_value(crit, A, c) >= value * (1 - 1e-9), (i, j)


def test_repeat_pattern_refuses_impossible_splits():
    assert repeat_pattern(7, 1).tolist() == [7]
    assert repeat_pattern(7, 7).tolist() == [1] * 7
    for m in (0, 8):
        with pytest.raises(ValueError, match="cannot spread 7 measurements"):
            repeat_pattern(7, m)
