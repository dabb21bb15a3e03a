"""Design on the two-link planar arm of Section 6.2 against the closed forms (eqs. 40-42).

With N = 2 measurements and sigma = 1 mm the test-pose optimum is (eq. 41)

    rho0_min^2 = sigma^2 / N * cos^2 q20 / (1 - |sin q20|) = (1 + |sin q20|) / 2,

reached by any plan with mean cos q2 = (1 - |sin q20|) / cos q20 (eq. 42), and the
D-optimal plan (mean cos q2 = 0, eq. 39) gives rho0_c^2 = 2 sigma^2 / N = 1 mm^2.

Note: the paper's Table 2 prints rho0^2 / rho_c^2 = 0.83 at q20 = 60 and 120 deg; eq. (41)
gives (1 + sin 60) / 2 = 0.933 there (0.75 at 30 and 150 deg agree). We test eq. (41).
"""

import numpy as np
import pytest

import doe
from doe.information import plan_rho0
from model import load_robot
from model.unknowns import Unknowns

SIGMA = 1.0
N = 2


def eq40_rho0(q20_deg, q2_deg, repeats, sigma=SIGMA):
    """rho0 from the paper's eq. (40) for measurement angles q2 (deg) with repeats."""
    m = float(np.sum(repeats))
    S = float(np.sum(repeats * np.cos(np.radians(q2_deg))))
    c0 = np.cos(np.radians(q20_deg))
    return np.sqrt(2 * sigma ** 2 * (m - c0 * S) / (m ** 2 - S ** 2))


@pytest.fixture(scope="module", params=[20, 30, 60, 90, 120, 150])
def planar_design(request):
    q20 = request.param
    result = doe.design("planar2r", test_poses=[[-45.0, q20]], measurements=N, sigma=SIGMA,
                        candidates=1000, seed=3)
    return q20, result


def test_rho0_reaches_eq41(planar_design):
    q20, result = planar_design
    expected = np.sqrt((1 + abs(np.sin(np.radians(q20)))) / 2)
    assert result.rho0 == pytest.approx(expected, rel=1e-3)
    # The relaxed bound is the same optimum (any mean cos q2 is reachable by two poses).
    assert result.bound == pytest.approx(expected, rel=1e-3)
    assert result.efficiency >= 0.999


def test_plan_meets_eq42(planar_design):
    q20, result = planar_design
    plan = result.plan
    assert plan.measurements == N
    mean_cos = np.sum(plan.repeats * np.cos(np.radians(plan.q[:, 1]))) / N
    s0, c0 = abs(np.sin(np.radians(q20))), np.cos(np.radians(q20))
    expected = 0.0 if abs(c0) < 1e-12 else (1 - s0) / c0      # q20 = 90: the limit is 0
    assert mean_cos == pytest.approx(expected, abs=2e-3)


def test_reported_rho0_is_eq40_of_the_plan(planar_design):
    q20, result = planar_design
    plan = result.plan
    assert result.rho0 == pytest.approx(eq40_rho0(q20, plan.q[:, 1], plan.repeats), rel=1e-9)


def test_d_optimal_plan_gives_one_mm(planar_design):
    q20, result = planar_design
    assert result.d_optimal_rho0 == pytest.approx(1.0, rel=1e-3)
    d = result.d_optimal_plan
    assert np.sum(d.repeats * np.cos(np.radians(d.q[:, 1]))) == pytest.approx(0.0, abs=5e-3)


def test_test_pose_plan_never_worse_than_d_optimal(planar_design):
    q20, result = planar_design
    assert result.rho0 <= result.d_optimal_rho0 * (1 + 1e-6)
    assert result.rho0 < result.random_rho0


def test_fig7_plan_rho0_matches_eq40():
    # Fig. 7's plans at the test pose (-45, 20) deg: q2 = +-46 (proposed), +-90 (D-optimal), +-10 (random).
    robot = load_robot("planar2r")
    unknowns = Unknowns.build(robot)
    for q2 in (46.0, 90.0, 10.0):
        q = np.array([[0.0, -q2], [0.0, q2]])
        got = plan_rho0(robot, q, [1, 1], unknowns, [[-45.0, 20.0]], SIGMA)
        assert got == pytest.approx(eq40_rho0(20.0, q[:, 1], np.array([1, 1])), rel=1e-9)


def test_several_test_poses_average_the_squares():
    # rho0^2 over two test poses is the mean of each pose's rho0^2 for the same plan.
    result = doe.design("planar2r", test_poses=[[-45.0, 20.0], [10.0, 120.0]], measurements=N,
                        sigma=SIGMA, candidates=500, seed=1)
    q2, r = result.plan.q[:, 1], result.plan.repeats
    expected = np.sqrt((eq40_rho0(20.0, q2, r) ** 2 + eq40_rho0(120.0, q2, r) ** 2) / 2)
    assert result.rho0 == pytest.approx(expected, rel=1e-9)
    # And the design does at least as well as each single-pose optimum allows for the mean.
    best_each = [(1 + abs(np.sin(np.radians(a)))) / 2 for a in (20.0, 120.0)]
    assert result.rho0 ** 2 >= np.mean(best_each) * (1 - 1e-6)


def test_several_test_poses_reach_their_closed_form_optimum():
    # Derivation (checked here, not in the paper): for planar2r with base and tool known,
    # M = N [[1, c], [c, 1]] with c the plan's mean cos q2, and test pose k has
    # J0k^T J0k = [[1, a_k], [a_k, 1]], a_k = cos q20_k.  The mean of the traces is
    # f(c) = 2 (1 - a c) / (N (1 - c^2)), a = mean_k a_k, minimised at c* = (1 - s) / a,
    # s = sqrt(1 - a^2), where N f = 1 + s.  So rho0_min = sigma sqrt((1 + s) / N); for one
    # test pose s = |sin q20| and this is eq. 41.  Every c in [-1, 1] is a mix of two
    # candidates, so the relaxed bound equals it too.  Catches a test-pose criterion scaled by
    # 1/n0 instead of 1/sqrt(n0) (the bound would come out 1/sqrt(2) too small here).
    q20 = np.radians([20.0, 120.0])
    a = np.mean(np.cos(q20))
    expected = SIGMA * np.sqrt((1 + np.sqrt(1 - a * a)) / N)
    result = doe.design("planar2r", test_poses=[[-45.0, 20.0], [10.0, 120.0]], measurements=N,
                        sigma=SIGMA, candidates=1000, seed=3)
    assert result.bound == pytest.approx(expected, rel=1e-3)
    assert result.rho0 == pytest.approx(expected, rel=1e-3)
    mean_cos = np.sum(result.plan.repeats * np.cos(np.radians(result.plan.q[:, 1]))) / N
    assert mean_cos == pytest.approx((1 - np.sqrt(1 - a * a)) / a, abs=2e-3)


def test_plan_criteria_are_the_closed_forms_of_the_covariance():
    # planar2r with base and tool known, sigma = 1: M = [[m, S], [S, m]] with S = sum r cos q2
    # over the m measurements, so M^-1 has det 1 / (m^2 - S^2), trace 2 m / (m^2 - S^2) and
    # largest eigenvalue 1 / (m - |S|).  SPEC's D, A, E in mm units.  Catches a D or E criterion
    # reported in the column-scaled coordinates (its log_scale or parameter_scale lost or wrong).
    result = doe.design("planar2r", test_poses=[[-45.0, 20.0]], measurements=N, sigma=SIGMA,
                        candidates=500, seed=1)
    for plan in (result.plan, result.d_optimal_plan):
        m = float(np.sum(plan.repeats))
        S = float(np.sum(plan.repeats * np.cos(np.radians(plan.q[:, 1]))))
        got = result.context.plan_criteria(plan)
        assert got["D"] == pytest.approx(-np.log(m * m - S * S), rel=1e-9, abs=1e-9)
        assert got["A"] == pytest.approx(2 * m / (m * m - S * S), rel=1e-9)
        assert got["E"] == pytest.approx(1 / (m - abs(S)), rel=1e-9)
