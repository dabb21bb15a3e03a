"""Non-geometric terms through the whole loop: simulate -> identify -> compensate, honesty of the
compliance estimates, the payload of compensation, simulate's spread of the terms.

The reference case of issue 11: kr270 with true gravity compliance of joints 2 and 3
(lumped unit-mass coefficients c2 = c3 = 0.3734 deg per kN·m, whose deflection of the
TCP reaches 0.5 mm over the workspace), tracker noise 0.01 mm.
"""

import json

import numpy as np
import pytest

import model
from doe.candidates import generate_candidates
from doe.simulate import nongeometric_stds, simulate, truth_document
from identify import identify
from identify.__main__ import main as identify_main
from identify.compensate import compensate, model_from_result
from identify.compensate_command import with_payload
from identify.report import result_document
from model.nongeometric import with_terms
from model.robot_file import robot_from_dict, robot_to_dict
from thresholds import chi2_interval, max_abs_z

C_TRUE = {"c2": 0.3734, "c3": 0.3734}
SIGMA = 0.01
TARGETS = np.array([[76.7, -56.9, 89.3, 45.1, 76.0, 57.2],
                    [0.0, -90.0, 90.0, 0.0, 45.0, 0.0],
                    [-120.0, -30.0, 20.0, 150.0, -80.0, 170.0]])


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


@pytest.fixture(scope="module")
def gravity(kr270):
    return with_terms(kr270, (2, 3))


@pytest.fixture(scope="module")
def poses(kr270):
    q = generate_candidates(kr270, 400, seed=3)
    return q[np.random.default_rng(0).choice(len(q), 40, replace=False)]


def _tcp(robot, q):
    return robot.positions(q, points=robot.tcp[None, :])[:, 0]


def test_deflection_of_the_reference_case_reaches_half_a_millimetre(gravity, kr270):
    q = generate_candidates(kr270, 2000, seed=1)
    deflection = np.linalg.norm(_tcp(gravity.with_deviations(C_TRUE), q) - _tcp(kr270, q), axis=1)
    assert 0.49 < deflection.max() < 0.51


def test_compliance_estimates_are_honest_and_the_geometric_fit_is_not(kr270, gravity, poses):
    # z = (c_hat - c) / std over n seeds is ~N(0, 1) (t with ~300 dof). Four statistics (mean and
    # variance of z for c2 and c3), each at 2.5e-4, family-wise false failure <= 1e-3:
    # |mean| < z_{1-1.25e-4} / sqrt(n); (n-1) var within the chi2(n-1) quantiles 1.25e-4, 1 - 1.25e-4.
    # Catches a std off by 1.6x or more (a torque in N·m instead of kN·m changes nothing, but a
    # Jacobian column missing the basis, the wrong a-posteriori scale or a biased model does).
    # The geometric model on the same data: its sigma is above 2x the noise (with a right model
    # sigma_hat / sigma ~ sqrt(chi2(dof)/dof), dof ~ 300, exceeds 1.3 with probability < 1e-9).
    n = 30
    z = {"c2": [], "c3": []}
    truth = gravity.deviation_vector(C_TRUE)
    for seed in range(n):
        m, _ = simulate(gravity, poses, rng=np.random.default_rng(seed), sigma=SIGMA, deviations=truth,
                        deviation_std=(0.5, 0.05, 0.0))
        if seed == 0:
            geometric = identify(kr270, m, before=False, residual_analysis=False, outliers="off")  # wrong on purpose
            assert geometric.sigma > 2.0 * SIGMA
        r = identify(gravity, m, before=False, residual_analysis=False, outliers="off")
        for name in z:
            k = r.unknowns.index(name)
            z[name].append((r.estimate[k] - C_TRUE[name]) / r.std[k])
    lo, hi = chi2_interval(n - 1, k=4)
    for name, values in z.items():
        values = np.array(values)
        assert abs(values.mean()) < max_abs_z(4) / np.sqrt(n), (name, values)
        assert lo < (n - 1) * values.var(ddof=1) < hi, (name, values)


def test_noise_free_simulate_identify_compensate_puts_the_true_tcp_on_target(gravity, poses):
    robot = with_terms(gravity, (2, 3), [(2, 1), (5, 2)])
    m, truth = simulate(robot, poses, rng=np.random.default_rng(11), sigma=0.0,
                        deviation_std=(0.5, 0.05, 0.02))
    assert abs(truth.deviation_dict()["c2"]) > 0.1
    result = identify(robot, m)
    document = json.loads(json.dumps(result_document(result)))
    calibrated = model_from_result(document)
    r = compensate(calibrated, TARGETS)
    true_robot = truth.true_robot()
    goal = _tcp(robot, TARGETS)
    assert np.linalg.norm(_tcp(true_robot, TARGETS) - goal, axis=1).min() > 0.1   # a real correction
    np.testing.assert_allclose(_tcp(true_robot, r.q), goal, rtol=0, atol=1e-6)


def test_payload_of_compensation_moves_the_gravity_torque(kr270, tmp_path, capsys):
    document = robot_to_dict(kr270)
    document["nongeometric"] = {"gravity": [2, 3],
                                "masses": [{"link": 2, "mass": 250.0, "com": [600.0, 0.0, 0.0]},
                                           {"link": 3, "mass": 120.0, "com": [500.0, 0.0, 40.0]}],
                                "payload": {"mass": 50.0, "com": [200.0, 0.0, 0.0]}}
    robot = robot_from_dict(document)
    _, truth = simulate(robot, TARGETS, rng=np.random.default_rng(2), deviation_std=(0.5, 0.05, 0.02))
    calibrated = model_from_result(json.loads(json.dumps(truth_document(truth))))
    heavy = with_payload(calibrated, "180,250,10,-20")
    r = compensate(heavy, TARGETS)
    production = truth.true_robot()
    production = production.replace(nongeometric=production.nongeometric.with_payload(180.0, (250.0, 10.0, -20.0)))
    np.testing.assert_allclose(_tcp(production, r.q), _tcp(robot, TARGETS), rtol=0, atol=1e-6)
    # The calibration payload's correction leaves the production robot off target.
    assert np.linalg.norm(_tcp(production, compensate(calibrated, TARGETS).q) - _tcp(robot, TARGETS),
                          axis=1).max() > 0.05
    # Lumped coefficients cannot take another payload: exit 2, one line.
    _, lumped_truth = simulate(with_terms(kr270, (2, 3)), TARGETS, rng=np.random.default_rng(2))
    result = tmp_path / "truth.json"
    result.write_text(json.dumps(truth_document(lumped_truth)))
    targets = tmp_path / "targets.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n" + "\n".join(",".join(map(str, t)) for t in TARGETS) + "\n")
    assert identify_main(["compensate", str(targets), "--result", str(result), "--payload", "100"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no link masses" in err


def test_simulated_spread_of_the_terms(kr270):
    robot = with_terms(kr270, (2, 3), [(1, 1)])
    std = nongeometric_stds(robot, 0.02)
    lim = robot.joint_limits
    q = np.random.default_rng(0).uniform(lim[:, 0], lim[:, 1], size=(200, 6))
    tau = np.abs(robot.nongeometric.torques(q)).max(axis=0)
    assert std["hs1_1"] == std["hc1_1"] == 0.02
    np.testing.assert_allclose([std["c2"] * tau[1], std["c3"] * tau[2]], 0.02, rtol=1e-12)


def test_simulate_and_identify_commands_with_a_nongeometric_robot_file(tmp_path, capsys):
    from doe.__main__ import main as doe_main

    robot_file = tmp_path / "kr270g.toml"
    from importlib import resources

    robot_file.write_text((resources.files("model.robots") / "kr270.toml").read_text()
                          + "\n[nongeometric]\ngravity = [2, 3]\nharmonics = [{ joint = 2, orders = [0, 1] }]\n")
    q = generate_candidates(model.load_robot("kr270"), 200, seed=5)[:30]
    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,q3,q4,q5,q6,repeats\n"
                    + "".join(f"{i + 1}," + ",".join(f"{v:.6f}" for v in row) + ",1\n" for i, row in enumerate(q)))
    meas, truth = tmp_path / "meas.csv", tmp_path / "truth.json"
    args = ["simulate", str(plan), "-o", str(meas), "--robot", str(robot_file), "--truth", str(truth)]
    assert doe_main(args + ["--nongeometric-std", "0.02", "--deviation-std", "0.5,0.05,0.02"]) == 2
    assert "give one" in capsys.readouterr().err
    assert doe_main(args + ["--nongeometric-std", "0.02"]) == 0
    document = json.loads(truth.read_text())
    assert document["simulation"]["nongeometric_std"] == 0.02
    assert "nongeometric" in document["robot"]
    capsys.readouterr()
    assert identify_main([str(meas), "--robot", str(robot_file), "-o", str(tmp_path / "r.json")]) == 0
    captured = capsys.readouterr()
    assert "hc2_0 removed from the model (held at nominal): it duplicates +1.00*dq2" in captured.err
    assert "(removed: duplicates +1.00*dq2)" in captured.out
    result = json.loads((tmp_path / "r.json").read_text())
    units = {p["name"]: p["unit"] for p in result["parameters"]}
    assert units["c2"] == "deg/kN·m" and units["hs2_1"] == "deg"
