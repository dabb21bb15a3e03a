"""The relaxed design: criteria derivatives, conic formulations, certificate, fallbacks.

Checked against the mathematics: finite differences of the criteria, the
equivalence theorem, an independent optimiser over the simplex, invariance
under column scaling.
"""

import numpy as np
import pytest

from doe.criteria import DCriterion, ECriterion, LCriterion, information, make_criterion
from doe.first_order import multiplicative_design
from doe.relaxation import build_relaxation, column_scale, solve_relaxation


def random_problem(rng, K=40, rows=3, n=5, k=2):
    F = rng.standard_normal((K, rows, n))
    C = rng.standard_normal((n, k))
    return F, C


def all_criteria(C, n, p=3):
    return [LCriterion(C), DCriterion(p), ECriterion(p, np.array([1.0, 2.0, 0.5]))]


def test_criterion_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    F, C = random_problem(rng)
    w = rng.random(F.shape[0])
    M = information(F, w / w.sum())
    for crit in all_criteria(C, F.shape[2]):
        G = crit.gradient(M)
        for _ in range(3):
            E = rng.standard_normal(M.shape)
            E = E + E.T
            h = 1e-6
            fd = (crit.value(M + h * E) - crit.value(M - h * E)) / (2 * h)
            assert np.sum(G * E) == pytest.approx(fd, rel=1e-5, abs=1e-9), crit.name


def test_sensitivities_are_directional_derivatives_and_sum_to_reference():
    # d_i = -<dPhi/dM, F_i^T F_i> for L (test-pose) and D, and sum_i w_i d_i = reference(M).
    rng = np.random.default_rng(2)
    F, C = random_problem(rng)
    w = rng.random(F.shape[0])
    w /= w.sum()
    M = information(F, w)
    A = np.einsum("kra,krb->kab", F, F)
    for crit in all_criteria(C, F.shape[2])[:2]:
        d = crit.sensitivities(M, F)
        G = crit.gradient(M)
        assert np.allclose(d, -np.einsum("ab,kab->k", G, A), rtol=1e-9)
        assert np.sum(w * d) == pytest.approx(crit.reference(M), rel=1e-9)


def test_value_is_invariant_under_column_scaling():
    # trace(C^T M^-1 C) does not depend on the units of the unknowns.
    rng = np.random.default_rng(3)
    F, C = random_problem(rng)
    w = np.full(F.shape[0], 1.0 / F.shape[0])
    s = np.exp(rng.uniform(-5, 5, F.shape[2]))
    plain = LCriterion(C).value(information(F, w))
    scaled = LCriterion(s[:, None] * C).value(information(F * s, w))
    assert scaled == pytest.approx(plain, rel=1e-9)
    assert np.allclose(column_scale(F * s) * s, column_scale(F), rtol=1e-12)


def independent_optimum(F, crit, rng):
    """Minimise the criterion over the simplex with scipy (softmax parametrisation)."""
    from scipy.optimize import minimize

    K = F.shape[0]

    def f(z):
        w = np.exp(z - z.max())
        w /= w.sum()
        v = float(crit.value(information(F, w)))
        return v if np.isfinite(v) else 1e10

    best = np.inf
    for _ in range(3):
        res = minimize(f, rng.standard_normal(K) * 0.1, method="L-BFGS-B", options={"maxiter": 3000})
        best = min(best, res.fun)
    return best


@pytest.mark.parametrize("make", [lambda C: LCriterion(C), lambda C: DCriterion(3)],
                         ids=["test-pose", "D"])
def test_conic_optimum_matches_independent_optimiser_and_certificate(make):
    rng = np.random.default_rng(4)
    F, C = random_problem(rng, K=30)
    crit = make(C)
    rd = solve_relaxation(F, crit)
    assert rd.status == "optimal"
    assert rd.efficiency >= 0.999
    ref = independent_optimum(F, crit, rng)
    assert rd.value <= ref + 1e-6 * abs(ref) + 1e-9
    # Equivalence theorem at the optimum: max_i d_i = reference (to the solver's accuracy).
    M = information(F, rd.weights)
    d = crit.sensitivities(M, F)
    assert np.max(d) == pytest.approx(crit.reference(M), rel=2e-3)
    # The support carries the maximal sensitivities.
    assert np.all(d[rd.support] >= crit.reference(M) * (1 - 2e-3))


def test_certificate_is_a_valid_lower_bound_for_poor_designs():
    # For any design w, efficiency(w) <= Phi* / Phi(w) (test-pose) and <= the det ratio (D).
    rng = np.random.default_rng(5)
    F, C = random_problem(rng, K=30)
    L, D = LCriterion(C), DCriterion(3)
    opt_L = solve_relaxation(F, L).value
    opt_D = solve_relaxation(F, D).value
    for _ in range(20):
        w = rng.dirichlet(np.full(F.shape[0], 0.3))
        M = information(F, w)
        assert L.efficiency(M, F) <= opt_L / L.value(M) + 1e-9
        # D: (det S / det S*)^(1/p) = exp((Phi* - Phi) / p)
        assert D.efficiency(M, F) <= np.exp((opt_D - D.value(M)) / D.p) + 1e-9


def test_e_certificate_bounds_the_true_efficiency():
    rng = np.random.default_rng(6)
    F, _ = random_problem(rng, K=30)
    E = ECriterion(3, np.array([1.0, 2.0, 0.5]))
    rd = solve_relaxation(F, E)
    assert rd.efficiency >= 0.99
    for _ in range(10):
        w = rng.dirichlet(np.full(F.shape[0], 0.3))
        M = information(F, w)
        # efficiency = lambda_min(w) / lambda_min* with lambda = 1 / Phi
        # certificate <= true efficiency <= lambda(w) / lambda(relaxed) since lambda* >= lambda(relaxed)
        assert E.efficiency(M, F) <= rd.value / E.value(M) * (1 + 1e-6)


def test_socp_and_sdp_formulations_agree():
    rng = np.random.default_rng(7)
    F, C = random_problem(rng, K=25)
    crit = LCriterion(C)
    values = []
    for form in ("socp", "sdp"):
        relax = build_relaxation(F, crit, formulation=form)
        relax.problem.solve(solver="CLARABEL")
        w = relax.weights()
        values.append(crit.value(information(F, w)))
    socp_value = relax.problem.value  # sdp objective is Phi itself
    assert values[0] == pytest.approx(values[1], rel=1e-5)
    assert socp_value == pytest.approx(values[1], rel=1e-5)


def test_build_returns_an_inspectable_vectorized_problem():
    rng = np.random.default_rng(8)
    for K in (10, 400):
        F, C = random_problem(rng, K=K)
        relax = build_relaxation(F, LCriterion(C))
        assert relax.problem.is_dcp()
        assert relax.formulation == "socp"
        # Vectorized: two constraint objects whatever K (no per-candidate expressions).
        assert len(relax.problem.constraints) == 2
        assert relax.variables["t"].shape == (K,)
        relax_d = build_relaxation(F, DCriterion(3))
        assert relax_d.problem.is_dcp() and len(relax_d.problem.constraints) == 2


def test_multiplicative_algorithm_decreases_the_test_pose_criterion():
    # Yu (2010): with exponent 1/2 the multiplicative update is monotone for L-optimality.
    rng = np.random.default_rng(9)
    F, C = random_problem(rng, K=60)
    crit = LCriterion(C)
    values, w = [], None
    for _ in range(15):
        fo = multiplicative_design(F, crit, weights=w, iterations=1, drop_below=0.0)
        values.append(fo.value)
        w = fo.weights
    assert np.all(np.diff(values) <= 1e-12)


def test_solver_failure_falls_back_and_reports_the_certificate():
    rng = np.random.default_rng(10)
    F, C = random_problem(rng, K=40)
    crit = LCriterion(C)
    # First attempt cannot converge in 2 iterations: the next attempt must take over.
    rd = solve_relaxation(F, crit, attempts=(("CLARABEL", {"max_iter": 2}), ("CLARABEL", {})))
    assert any("max_iter" in m for m in rd.messages)
    assert rd.status == "optimal" and rd.efficiency >= 0.999
    # Every attempt fails: the first-order design, with its own certificate.
    rd = solve_relaxation(F, crit, attempts=(("CLARABEL", {"max_iter": 2}),), first_order_iterations=5)
    assert rd.status in ("first-order", "inaccurate")
    assert any("conic solver failed" in m or "status" in m for m in rd.messages)
    M = information(F, rd.weights)
    assert rd.efficiency == pytest.approx(crit.efficiency(M, F), rel=1e-9)
    assert 0 < rd.efficiency <= 1


def test_kr270_certificate_holds_on_every_candidate():
    import model
    from doe.candidates import generate_candidates
    from doe.information import measurement_rows, test_pose_rows
    from model.unknowns import Unknowns

    robot = model.load_robot("kr270")
    unknowns = Unknowns.build(robot)
    q = generate_candidates(robot, 3000, seed=2)
    F = measurement_rows(robot, q, unknowns)
    s = column_scale(F)
    crit = make_criterion("test-pose", n_parameters=unknowns.n_parameters, scale=s,
                          J0=test_pose_rows(robot, robot.test_pose, unknowns))
    rd = solve_relaxation(F * s, crit)
    assert unknowns.size == 33
    assert rd.status == "optimal" and rd.efficiency >= 0.999
    # Recompute the certificate in SPEC units, unscaled: Phi(w) / max_i ||F_i M^-1 J0^T||_F^2.
    J0 = test_pose_rows(robot, robot.test_pose, unknowns)
    M = np.einsum("k,kra,krb->ab", rd.weights, F, F)
    G = np.linalg.solve(M, J0.T)
    phi = np.trace(J0 @ G)
    d = np.sum((F @ G) ** 2, axis=(1, 2))
    assert phi == pytest.approx(rd.value, rel=1e-8)
    assert phi / d.max() == pytest.approx(rd.efficiency, rel=1e-6)


def test_sensitivity_matrix_gives_the_sensitivities():
    # d_i = <F_i^T F_i, Q(M)> for L and D (with and without nuisance); E has no such Q.
    rng = np.random.default_rng(11)
    F, C = random_problem(rng, K=40, n=6)
    M = information(F, rng.dirichlet(np.ones(40)))
    A = np.einsum("kra,krb->kab", F, F)
    for crit in (LCriterion(C), DCriterion(3), DCriterion(6)):
        Q = crit.sensitivity_matrix(M)
        assert np.allclose(Q, Q.T)
        assert np.einsum("kab,ab->k", A, Q) == pytest.approx(crit.sensitivities(M, F), rel=1e-10)
    assert ECriterion(3, np.ones(3)).sensitivity_matrix(M) is None
    assert LCriterion(C).sensitivity_matrix(information(F[:1], np.ones(1))) is None


@pytest.mark.parametrize("make", [lambda C: LCriterion(C), lambda C: DCriterion(3)], ids=["test-pose", "D"])
def test_multiplicative_algorithm_on_packed_matrices_equals_the_rows(make):
    # The packed path (M and d_i as matrix-vector products with the F_i^T F_i) runs the same
    # iterations as the rows, compactions and early stop included.
    rng = np.random.default_rng(12)
    F, C = random_problem(rng, K=300, n=6)
    crit = make(C)
    kw = dict(iterations=400, drop_below=1e-4, check_every=40, target_efficiency=0.999)
    packed = multiplicative_design(F, crit, **kw)
    rows = multiplicative_design(F, crit, packed_memory=0, **kw)
    assert packed.iterations == rows.iterations and rows.iterations < 400
    assert np.count_nonzero(packed.weights) == np.count_nonzero(rows.weights) < 300
    assert packed.weights == pytest.approx(rows.weights, rel=1e-9, abs=1e-15)
    assert packed.value == pytest.approx(rows.value, rel=1e-12)
    assert packed.efficiency == pytest.approx(rows.efficiency, rel=1e-9)
