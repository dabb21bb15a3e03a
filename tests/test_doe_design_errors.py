"""Design inputs that cannot work: too few or degenerate candidates, singular first-order designs,
test poses that compensation would reject.

Ranks are checked against counting (a pose moves a rigid tool: at most 6 new directions), the
dependent combination of planar2r with q2 = 0 against the chain (only px1 + px2 is seen).
"""

import numpy as np
import pytest

import doe
from doe.candidates import generate_candidates
from doe.correctable import check_test_poses
from doe.criteria import DCriterion, LCriterion, information
from doe.first_order import SingularDesignError, multiplicative_design
from doe.information import measurement_rows
from doe.optimal_design import check_candidates, minimum_poses
from doe.relaxation import solve_relaxation
from model import load_robot
from model.errors import IdentifiabilityError, UserError
from model.unknowns import Unknowns


@pytest.fixture(scope="module")
def kr270():
    return load_robot("kr270")


@pytest.fixture(scope="module")
def planar():
    return load_robot("planar2r")


def random_rows(rng, K, rows, n):
    return rng.standard_normal((K, rows, n))


# --- the multiplicative algorithm never ends in a LinAlgError -----------------------------------

def test_first_order_on_singular_candidates_is_a_clear_error():
    rng = np.random.default_rng(1)
    F = random_rows(rng, 40, 3, 5)
    F[:, :, 4] = 0.0                       # the last unknown is seen by no candidate
    for crit in (LCriterion(rng.standard_normal((5, 2))), DCriterion(3)):
        with pytest.raises(SingularDesignError, match="40 candidate poses cannot identify every unknown"):
            multiplicative_design(F, crit)
        # A user error (one line on the command line), not a numpy.linalg.LinAlgError.
        assert issubclass(SingularDesignError, UserError)
        with pytest.raises(SingularDesignError):
            solve_relaxation(F, crit)


def test_first_order_singular_start_restarts_from_the_uniform_design():
    rng = np.random.default_rng(2)
    F = random_rows(rng, 30, 2, 4)            # one candidate has rank 2 < 4
    crit = LCriterion(rng.standard_normal((4, 3)))
    start = np.zeros(30)
    start[0] = 1.0
    assert not np.isfinite(crit.value(information(F, start)))
    fo = multiplicative_design(F, crit, weights=start, iterations=50)
    uniform = multiplicative_design(F, crit, iterations=50)
    # The same iterates as from the uniform design (monotone for L with exponent 1/2: below it).
    np.testing.assert_allclose(fo.weights, uniform.weights, rtol=1e-12, atol=1e-15)
    assert np.isfinite(fo.value) and fo.value <= float(crit.value(information(F, np.ones(30) / 30)))


def test_first_order_update_that_makes_m_singular_is_undone():
    rng = np.random.default_rng(3)
    F = random_rows(rng, 30, 2, 4)
    crit = LCriterion(rng.standard_normal((4, 3)))
    # Dropping every weight below 0.99 of the largest leaves about one candidate: M singular.
    fo = multiplicative_design(F, crit, iterations=20, drop_below=0.99)
    M = information(F, fo.weights)
    assert np.isfinite(fo.value) and fo.value == pytest.approx(float(crit.value(M)), rel=1e-12)
    assert np.all(np.isfinite(fo.sensitivities)) and 0 < fo.efficiency <= 1
    assert np.count_nonzero(fo.weights) >= 2           # a single rank-2 candidate cannot give rank 4
    assert fo.weights.sum() == pytest.approx(1.0)


# --- candidates checked up front -----------------------------------------------------------------

def test_too_few_candidates_report_the_count_and_the_rank(kr270):
    u = Unknowns.build(kr270)
    q = generate_candidates(kr270, 3, seed=0)
    F = measurement_rows(kr270, q, u)
    m_min, _ = minimum_poses(kr270, u)
    assert (u.size, m_min) == (33, 5)
    # 3 poses of a rigid 3-point tool: 3 x 6 rigid motions + 3 shape directions = rank 21.
    with pytest.raises(IdentifiabilityError, match=r"^--candidates 3: 3 candidate poses cannot identify the "
                                                   r"33 unknowns \(rank 21 of 33\): .*at least 5 distinct "
                                                   r"pose\(s\); raise --candidates$") as e:
        check_candidates(kr270, u, q, F, source="--candidates 3", hint="raise --candidates")
    assert len(e.value.names) == 33
    # Repeating the same 3 poses four times adds no rank: counted as 3 distinct poses.
    q12 = np.tile(q, (4, 1))
    with pytest.raises(IdentifiabilityError, match=r"12 candidate poses \(3 distinct\) .*rank 21 of 33"):
        check_candidates(kr270, u, q12, measurement_rows(kr270, q12, u))


def test_enough_candidates_pass_the_check(kr270):
    u = Unknowns.build(kr270)
    q = generate_candidates(kr270, 40, seed=0)
    rep = check_candidates(kr270, u, q, measurement_rows(kr270, q, u))
    assert rep.full_rank and rep.rank == 33


def test_degenerate_candidates_name_the_dependent_unknowns(planar):
    # q2 = 0: the point is at R(q1) (px1 + px2) e_x, so only px1 + px2 is seen.
    u = Unknowns.build(planar)
    q = np.c_[np.linspace(-170, 170, 20), np.zeros(20)]
    with pytest.raises(IdentifiabilityError, match=r"^c0\.csv: the 20 candidate poses cannot identify px1, px2: "
                                                   r".*\[(\+1\.00\*px1 -1\.00\*px2|\+1\.00\*px2 -1\.00\*px1)\]") as e:
        check_candidates(planar, u, q, measurement_rows(planar, q, u), source="c0.csv")
    assert set(e.value.names) == {"px1", "px2"}
    with pytest.raises(IdentifiabilityError, match=r"^the candidates: the 20 candidate poses cannot identify "
                                                   r"px1, px2"):
        doe.design(planar, measurements=2, candidates=q)


def test_design_with_too_few_candidates_is_an_identifiability_error(kr270):
    with pytest.raises(IdentifiabilityError, match=r"^--candidates 4: 4 candidate poses .*at least 5"):
        doe.design(kr270, candidates=4)


# --- test poses: the check of doe evaluate ----------------------------------------------------------

@pytest.mark.parametrize("robot_name, q0, pattern", [
    ("planar2r", [0.0, 200.0], r"^test pose 1: target q2 = 200\.000000 outside the joint limits \[-180, 180\]$"),
    ("kr270", [0, 10, 0, 0, 0, 0], r"^test pose 1: target q2 = 10\.000000 outside the joint limits \[-145, 0\]$"),
    ("planar2r", [-45.0, 0.0], r"^test pose 1: target near a singularity"),   # arm stretched out
])
def test_test_pose_that_cannot_be_compensated_is_rejected(robot_name, q0, pattern):
    robot = load_robot(robot_name)
    with pytest.raises(UserError, match=pattern):
        check_test_poses(robot, [q0])
    with pytest.raises(UserError, match=pattern):
        doe.design(robot, test_poses=[q0], measurements=max(2, minimum_poses(robot, Unknowns.build(robot))[0]),
                   candidates=50)
    # The second test pose is named as such.
    with pytest.raises(UserError, match=pattern.replace("test pose 1", "test pose 2")):
        check_test_poses(robot, [robot.test_pose, q0])


def test_test_poses_within_limits_pass(kr270, planar):
    assert check_test_poses(planar, [[-45.0, 20.0], [10.0, 120.0]]) is True     # 2 joints: TCP only
    assert check_test_poses(kr270, kr270.test_pose[None]) is False
