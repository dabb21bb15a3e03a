"""Exact designs: efficient rounding, repeat patterns, exchange, the rank argument."""

import itertools

import numpy as np
import pytest

from doe.criteria import LCriterion, information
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


@pytest.mark.parametrize("seed", range(5))
def test_efficient_rounding_sums_and_stays_close(seed):
    rng = np.random.default_rng(seed)
    w = np.zeros(30)
    support = rng.choice(30, 7, replace=False)
    w[support] = rng.dirichlet(np.ones(7))
    for N in (7, 10, 18, 55):
        n = efficient_rounding(w, N)
        assert n.sum() == N
        assert np.all(n[w == 0] == 0) and np.all(n[support] >= 1)
        # Efficient rounding is within the support size of N w (loss bounded by s / N).
        assert np.max(np.abs(n - N * w)) <= support.size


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
