"""--method two-step: the paper's two steps as variable projection converge like the joint method."""

import numpy as np
import pytest

import model
from identify import identify
from test_identify_support import simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def test_two_step_on_six_poses_converges_in_a_few_iterations_to_the_joint_optimum(kr270):
    """6 poses x 3 points (the fewest kr270 can be identified from, strongly correlated unknowns).

    The plain alternation (step 2 with stations and tool held) needed thousands of alternations
    here (issue 13: 5000 and not converged on a designed 6-pose plan); variable projection takes
    the Gauss-Newton step of the reduced problem and converges like the joint method.
    """
    for seed in (0, 1):
        m, _ = simulate_measurements(kr270, np.random.default_rng(80 + seed), n_configs=6, sigma=0.01)
        joint = identify(kr270, m, outliers="off")
        two = identify(kr270, m, outliers="off", method="two-step")
        assert joint.converged and two.converged
        assert two.iterations <= joint.iterations + 3, (two.iterations, joint.iterations)
        assert two.step_iterations[1] == two.iterations
        assert abs(two.cost - joint.cost) <= 1e-8 * joint.cost
        assert np.max(np.abs(two.estimate - joint.estimate) / joint.std) < 1e-3
