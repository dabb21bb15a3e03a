"""Continuous refinement of poses: gradient against finite differences, feasibility, improvement."""

import numpy as np
import pytest

from doe.candidates import generate_candidates
from doe.criteria import make_criterion
from doe.information import measurement_rows, plan_rho0
from doe.information import test_pose_rows as pose_rows
from doe.refinement import plan_value_and_gradient, refine_poses
from doe.relaxation import column_scale
from model import load_robot
from model.unknowns import Unknowns


def setup(name, K=6, seed=0, criterion="test-pose"):
    robot = load_robot(name)
    unknowns = Unknowns.build(robot)
    q = generate_candidates(robot, K, seed=seed)
    scale = column_scale(measurement_rows(robot, generate_candidates(robot, 200, seed=9), unknowns))
    crit = make_criterion(criterion, n_parameters=unknowns.n_parameters, scale=scale,
                          J0=pose_rows(robot, robot.test_pose, unknowns))
    return robot, unknowns, q, scale, crit


@pytest.mark.parametrize("criterion", ["test-pose", "D", "A"])
def test_gradient_matches_finite_differences_of_the_criterion(criterion):
    robot, unknowns, q, scale, crit = setup("kr270", K=6, seed=1, criterion=criterion)
    r = np.array([2, 1, 1, 3, 1, 2])
    v, g = plan_value_and_gradient(robot, unknowns, q, r, crit, scale)
    rng = np.random.default_rng(0)
    # Along the gradient itself (largest signal), then random directions (tolerance scaled by |g|).
    for k, dq in enumerate([g / np.linalg.norm(g)] + [rng.standard_normal(q.shape) for _ in range(3)]):
        h = 1e-3
        vp, _ = plan_value_and_gradient(robot, unknowns, q + h * dq, r, crit, scale)
        vm, _ = plan_value_and_gradient(robot, unknowns, q - h * dq, r, crit, scale)
        tol = 1e-5 * abs(np.sum(g * dq)) if k == 0 else 1e-4 * np.linalg.norm(g) * np.linalg.norm(dq)
        assert np.sum(g * dq) == pytest.approx((vp - vm) / (2 * h), abs=tol)


def test_refined_kr270_plan_is_better_and_feasible():
    robot, unknowns, q, scale, crit = setup("kr270", K=8, seed=2)
    r = np.full(8, 2)
    rp = refine_poses(robot, unknowns, q, r, crit, scale, max_iterations=60)
    assert rp.accepted and rp.value < rp.start_value
    assert np.all(robot.within_limits(rp.q, tolerance=0.0)) and np.all(robot.within_workcell(rp.q))
    before = plan_rho0(robot, q, r, unknowns, robot.test_pose[None], 0.01)
    after = plan_rho0(robot, rp.q, r, unknowns, robot.test_pose[None], 0.01)
    assert after < before
    assert after == pytest.approx(0.01 * np.sqrt(rp.value), rel=1e-6)


def test_refinement_reaches_the_planar_optimum_from_a_poor_start():
    # From q2 = +-10 deg (Fig. 7's random plan) to mean cos q2 = (1 - sin 20)/cos 20 (eq. 42).
    robot = load_robot("planar2r")
    unknowns = Unknowns.build(robot)
    scale = np.ones(2)
    crit = make_criterion("test-pose", n_parameters=2, scale=scale,
                          J0=pose_rows(robot, [[-45.0, 20.0]], unknowns))
    q = np.array([[0.0, -10.0], [0.0, 10.0]])
    rp = refine_poses(robot, unknowns, q, [1, 1], crit, scale)
    assert rp.accepted
    mean_cos = np.mean(np.cos(np.radians(rp.q[:, 1])))
    s20 = np.sin(np.radians(20.0))
    assert mean_cos == pytest.approx((1 - s20) / np.cos(np.radians(20.0)), abs=1e-4)
    assert np.sqrt(rp.value) == pytest.approx(np.sqrt((1 + s20) / 2), rel=1e-6)   # sigma = 1


def test_refinement_keeps_an_optimal_start():
    # Already optimal: nothing better exists, the start is returned unchanged.
    robot = load_robot("planar2r")
    unknowns = Unknowns.build(robot)
    crit = make_criterion("test-pose", n_parameters=2, scale=np.ones(2),
                          J0=pose_rows(robot, [[-45.0, 90.0]], unknowns))
    q = np.array([[0.0, -90.0], [0.0, 90.0]])            # D-optimal = test-pose optimal at q20 = 90
    rp = refine_poses(robot, unknowns, q, [1, 1], crit, np.ones(2))
    # Whether or not the refinement reports a move, the plan it returns must still be optimal:
    # rho0 = 1 mm and mean cos q2 = 0 (eq. 42 at q20 = 90 deg); unchanged when not accepted.
    assert rp.value <= rp.start_value * (1 + 1e-12)
    assert np.sqrt(rp.value) == pytest.approx(1.0, rel=1e-9)
    assert np.mean(np.cos(np.radians(rp.q[:, 1]))) == pytest.approx(0.0, abs=1e-6)
    assert rp.accepted or np.array_equal(rp.q, q)


def test_refined_plan_keeps_its_prediction_at_the_prior_and_in_monte_carlo():
    # The test-pose criterion alone let refinement reach plans with condition 1e9 whose rho0
    # (3.5 um predicted) was 43 um in Monte Carlo; refinement now accepts only plans whose
    # criterion holds at geometries drawn from the deviation prior (doe.robustness; this
    # replaced a cap of condition 1e5), checked here by an independent Monte Carlo.
    import doe
    from doe.evaluate import evaluate
    from doe.robustness import ROBUST_EFFICIENCY, prior_efficiency
    from model import load_robot

    robot = load_robot("kr270")
    r = doe.design(robot, measurements=18, poses=6, candidates=3000, random_plans=5)
    space = r.context
    e = prior_efficiency(space.prior, space.unknowns, r.plan.q, r.plan.repeats, space.criterion("test-pose"),
                         space.scale)
    assert e >= ROBUST_EFFICIENCY
    mc = evaluate(robot, r.plan, test_poses=robot.test_pose[None], sigma=0.01, trials=150, seed=3)
    # The accepted plan's criterion stays within 2 % of its nominal value at prior geometries
    # (ROBUST_EFFICIENCY), so the Monte-Carlo RMS (which draws its geometries from that prior)
    # may differ from the prediction by 2 % plus sampling: 3.29 standard errors of the RMS,
    # estimated from the trials (about 4 % at 150 trials), false failure 1e-3.  Catches a
    # condition-1e9 plan like the one above (Monte Carlo 12x its prediction).
    from thresholds import rms_standard_error
    se = rms_standard_error(mc.errors)
    assert abs(mc.mc_rho0 - r.rho0) < 3.29 * se + (1 / np.sqrt(ROBUST_EFFICIENCY) - 1) * r.rho0, \
        (r.rho0, mc.mc_rho0, se)
