"""``doe evaluate``: the Monte-Carlo rho0 (simulate -> identify -> compensate -> true robot) agrees
with the predicted one; the loop is exact without noise."""

import io
import json

import numpy as np
import pytest

import identify
import model
from doe.__main__ import main as doe_main
from doe.evaluate import ProgressBar, evaluate, rms_confidence_interval
from doe.plan import Plan, plan_to_csv
from doe.simulate import simulate
from identify.compensate import CalibratedModel, compensate
from thresholds import rms_standard_error

# A 6-pose KR-270 plan (random, within limits and work cell; rho0 = 0.042 mm), 3 repeats each.
KR_PLAN = Plan(np.array([[38, -144, 110, 79, -35, -9], [-70, -3, 4, -160, 64, -69],
                         [-36, -11, -95, -8, 95, 16], [-53, -57, 106, -93, 123, 110],
                         [-167, -81, 19, -66, 122, 58], [137, -127, 33, -8, 57, -37]], float),
               np.array([3, 3, 3, 3, 3, 3]))


def eq40(q2_deg, q20_deg, sigma):
    """Paper eq. 40 [mm]: rho0 of a planar2r plan with link-length deviations identified."""
    c = np.cos(np.radians(q2_deg))
    m, s = c.size, c.sum()
    return np.sqrt(2 * sigma ** 2 * (m - np.cos(np.radians(q20_deg)) * s) / (m * m - s * s))


def test_simulated_csv_reads_back_and_noise_free_loop_is_exact(tmp_path):
    robot = model.load_robot("kr270")
    measurements, truth = simulate(robot, KR_PLAN, rng=np.random.default_rng(11), sigma=0.0, stations=2,
                                   missing=0.1)
    path = tmp_path / "meas.csv"
    path.write_text(identify.measurements_to_csv(measurements))
    back = identify.read_measurements(path, robot)
    assert back.station_ids == ("S1", "S2") and back.n_rows == measurements.n_rows
    np.testing.assert_allclose(back.xyz, measurements.xyz, atol=1e-6)
    # Noise-free: identification recovers the truth, compensation is then exact on the true robot.
    result = identify.identify(robot, back)
    est = CalibratedModel(robot, robot.deviation_vector(result.deviations), np.asarray(result.tool_points))
    np.testing.assert_allclose(est.deviations, truth.deviations, atol=1e-5)
    q0 = np.array([robot.test_pose, [10, -70, 80, 30, 50, -20]])
    q = compensate(est, q0).q
    true_robot = truth.true_robot()
    tcp_true = true_robot.positions(q, points=true_robot.tcp[None])[:, 0]
    tcp_target = robot.positions(q0, points=robot.tcp[None])[:, 0]
    np.testing.assert_allclose(tcp_true, tcp_target, atol=1e-6)


Z_FAMILY = 3.29       # two-sided normal quantile at 1e-3: the false-failure rate of each check


def _assert_reports_its_trials(res):
    # mc_rho0 is the RMS of the trial errors and mc_ci95 the 95 % CLT interval of their mean
    # square, both recomputed here from SPEC's definitions.  Catches a mean |e| (8 % low) or a
    # 90 % interval (z 1.645) anywhere between the trials and the report.
    e2 = np.mean(res.errors ** 2, axis=1)
    e2 = e2[np.isfinite(e2)]
    assert res.mc_rho0 == pytest.approx(np.sqrt(e2.mean()), rel=1e-12)
    half = 1.959964 * e2.std(ddof=1) / np.sqrt(e2.size)
    assert res.mc_ci95 == pytest.approx((np.sqrt(max(e2.mean() - half, 0.0)), np.sqrt(e2.mean() + half)),
                                        rel=1e-6)


@pytest.fixture(scope="module")
def planar_monte_carlo():
    robot = model.load_robot("planar2r")
    plan = Plan(np.array([[0.0, -46.0], [0.0, 46.0]]), np.array([1, 1]))
    return evaluate(robot, plan, sigma=1.0, trials=1000, seed=3)


def test_monte_carlo_matches_eq40_on_planar2r(planar_monte_carlo):
    res = planar_monte_carlo
    expected = eq40([-46.0, 46.0], 20.0, 1.0)
    assert res.rho0 == pytest.approx(expected, rel=1e-9)
    _assert_reports_its_trials(res)
    # planar2r is linear in px1, px2: the Monte-Carlo mean square is eq. 40 up to the
    # compensation's second-order joint error (relative ~sigma / link = 1e-3, allowed 0.5 %).
    # With T = 1000 the RMS has a standard error near 1.7 %; failure rate 1e-3 at Z_FAMILY.
    se = rms_standard_error(res.errors)
    assert abs(res.mc_rho0 - expected) < Z_FAMILY * se + 0.005 * expected, (res.mc_rho0, expected, se)
    assert res.position_only and res.failures == 0
    # Uncompensated: TCP error J dpi with dTCP/dpx1, dTCP/dpx2 unit vectors and independent
    # deviations of std 0.5 mm: E|e|^2 = 0.25 + 0.25 = 0.5 mm^2.  The mean of T squared 2-D
    # Gaussian norms has relative std <= sqrt(2 / T) = 4.5 %; 3.29 of them: 14.7 %.
    u2 = np.nanmean(res.uncompensated ** 2)
    assert u2 == pytest.approx(0.5, rel=Z_FAMILY * np.sqrt(2 / res.trials))


def test_monte_carlo_matches_prediction_on_kr270():
    robot = model.load_robot("kr270")
    res = evaluate(robot, KR_PLAN, sigma=0.01, trials=200, seed=1)
    _assert_reports_its_trials(res)
    # The prediction is first order in the deviations (0.5 mm, 0.03 deg); the linearisation
    # bias of rho0 is allowed 1 % (measured on this plan, 3,000 trials: -0.3 % +- 0.9 %).  Failure rate 1e-3 at
    # Z_FAMILY standard errors of the RMS estimated from the trials (about 3.2 % at T = 200).
    se = rms_standard_error(res.errors)
    assert abs(res.mc_rho0 - res.rho0) < Z_FAMILY * se + 0.01 * res.rho0, (res.mc_rho0, res.rho0, se)
    assert not res.position_only
    assert res.uncompensated_rms > 5 * res.mc_rho0


def test_rms_confidence_interval_covers_the_true_rms():
    # Coverage of the 95 % interval over R = 4000 samples of T = 400 anisotropic 3-D errors.
    # The CLT interval of a skewed mean square undercovers a little at finite T (measured with
    # 20,000 samples: 0.940 at T = 200, 0.948 at T = 500, 0.946 at T = 1000), allowed 0.01 below.
    # Binomial std at 0.95 is 0.0034: accepting [0.95 - 0.01 - 3.29 std, 0.95 + 3.29 std] fails a
    # correct interval with probability < 1e-3, and a 90 % interval (coverage 0.90, std 0.0047)
    # passes with probability < 1e-6.
    rng = np.random.default_rng(0)
    scales = np.array([1.0, 0.5, 0.2])                # anisotropic 3-D errors, rho^2 = sum scales^2
    rho = np.sqrt(np.sum(scales ** 2))
    R, T = 4000, 400
    e2 = np.sum((rng.normal(size=(R, T, 3)) * scales) ** 2, axis=2)
    covered = sum(lo <= rho <= hi for lo, hi in map(rms_confidence_interval, e2))
    std = np.sqrt(0.95 * 0.05 / R)
    assert 0.95 - 0.01 - Z_FAMILY * std <= covered / R <= 0.95 + Z_FAMILY * std, covered / R


def test_progress_bar_is_quiet_off_terminal():
    # Issue 12: progress only on a terminal; a log file or a pipe gets nothing.
    out = io.StringIO()
    bar = ProgressBar(20, stream=out)
    for k in range(20):
        bar.update(k + 1)
    bar.close()
    assert out.getvalue() == ""


def test_cli_report_prediction_only(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,-90,1\n2,0,90,1\n")
    report = tmp_path / "evaluate.json"
    assert doe_main(["evaluate", str(plan), "--robot", "planar2r", "--sigma", "1",
                     "--test-pose=-45,20", "--report", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert doc["schema_version"] == 1 and doc["trials"] == 0
    assert doc["rho0"] == pytest.approx(1.0, rel=1e-9)          # D-optimal plan: sqrt(2 sigma^2 / m)


def test_cli_report_with_trials(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,-10,1\n2,0,10,1\n")
    report = tmp_path / "evaluate.json"
    assert doe_main(["evaluate", str(plan), "--robot", "planar2r", "--sigma", "1", "--trials", "50",
                     "--report", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert doc["trials"] == 50 and doc["mc_ci95"][0] < doc["mc_rho0"] < doc["mc_ci95"][1]
    assert doc["rho0"] == pytest.approx(eq40([-10.0, 10.0], 20.0, 1.0), rel=1e-9)
    captured = capsys.readouterr()
    assert captured.err == "" and "Monte Carlo" in captured.out    # no progress off a terminal


@pytest.mark.parametrize("plan_text, flags, message", [
    ("pose,q1,q2,q3,q4,q5,q6,repeats\n1,0,-90,90,0,45,0,3\n", [], "cannot identify"),
    (plan_to_csv(KR_PLAN), ["--trials", "-1"], "--trials"),
    (plan_to_csv(KR_PLAN), ["--test-pose=1,2,3"], "--test-pose"),
    (plan_to_csv(KR_PLAN), ["--fix", "px9"], "px9"),
    (plan_to_csv(KR_PLAN), ["--known", "robot"], "--known"),
    ("pose,q1,q2,q3,q4,q5,q6,repeats\n1,0,10,90,0,45,0,3\n", [], "outside the joint limits"),
    (plan_to_csv(KR_PLAN), ["--test-pose=0,-90,90,0,0,0"], "test pose 1: target near a singularity"),
])
def test_cli_errors_exit_2_one_line_no_report(tmp_path, capsys, plan_text, flags, message):
    plan = tmp_path / "plan.csv"
    plan.write_text(plan_text)
    report = tmp_path / "evaluate.json"
    assert doe_main(["evaluate", str(plan), "--report", str(report)] + flags) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not report.exists()


def test_cli_unidentifiable_plan_names_the_file_and_the_dependent_combination(tmp_path, capsys):
    # planar2r with q2 = 0 at every pose: the tool sits at (px1 + px2)(cos q1, sin q1), so only
    # px1 + px2 is seen and px1 - px2 leaves every measurement unchanged (null vector (1, -1)/sqrt 2).
    plan = tmp_path / "straight.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,0,2\n2,30,0,1\n3,60,0,1\n")
    report = tmp_path / "evaluate.json"
    assert doe_main(["evaluate", str(plan), "--robot", "planar2r", "--report", str(report)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"{plan} (4 measurements, 3 poses) cannot identify px1, px2:" in err
    assert "[+1.00*px1 -1.00*px2]" in err
    assert not report.exists()
    # The same plan identifies the sum once px2 is held.
    assert doe_main(["evaluate", str(plan), "--robot", "planar2r", "--fix", "px2"]) == 0


def test_unidentifiable_plan_error_counts_equations_and_lists_the_unknowns():
    from doe.evaluate import unidentifiable_plan_error
    from model.errors import IdentifiabilityError

    robot = model.load_robot("kr270")
    plan = Plan(KR_PLAN.q[:3], np.array([2, 1, 1]))
    e = unidentifiable_plan_error(robot, plan, source="few.csv")
    msg = str(e)
    # 3 distinct poses x 3 points x 3 coordinates = 27 equations for 18 + 6 + 9 = 33 unknowns.
    assert msg.startswith("few.csv (4 measurements, 3 poses: 27 distinct equations for 33 unknowns) "
                          "cannot identify ")
    assert "px1" in e.names and "\n" not in msg
    with pytest.raises(IdentifiabilityError, match=r"^few\.csv \(4 measurements.*cannot identify"):
        evaluate(robot, plan, source="few.csv")


def test_cli_plan_in_radians_is_an_error_naming_angle_unit_rad(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text(plan_to_csv(Plan(np.radians(KR_PLAN.q), KR_PLAN.repeats)))
    assert doe_main(["evaluate", str(plan)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("python -m doe evaluate: error: ")
    assert str(plan) in err and "--angle-unit rad" in err


def test_monte_carlo_warnings_flag_failures_and_a_prediction_outside_the_interval():
    from doe.evaluate import EvaluationResult
    from doe.evaluate_command import monte_carlo_warnings

    fine = EvaluationResult(rho0=1.0, trials=1000, mc_rho0=1.01, mc_ci95=(0.97, 1.05), failures=3)
    assert monte_carlo_warnings(fine) == []
    failing = EvaluationResult(rho0=1.0, trials=1000, mc_rho0=1.01, mc_ci95=(0.97, 1.05), failures=20)
    assert any("20 of 1000 trials failed" in m for m in monte_carlo_warnings(failing))
    optimistic = EvaluationResult(rho0=3.5, trials=200, mc_rho0=43.1, mc_ci95=(37.8, 47.8))
    assert any("outside the Monte-Carlo 95% interval" in m for m in monte_carlo_warnings(optimistic))
    one_trial = EvaluationResult(rho0=1.0, trials=1, mc_rho0=1.2, mc_ci95=(float("nan"), float("nan")))
    assert monte_carlo_warnings(one_trial) == []


def test_one_trial_report_is_valid_json(tmp_path, capsys):
    import json

    from doe.__main__ import main

    plan = tmp_path / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,45.556,1\n2,0,-45.556,1\n")
    report = tmp_path / "ev.json"
    assert main(["evaluate", str(plan), "--robot", "planar2r", "--sigma", "1", "--trials", "1",
                 "--report", str(report)]) == 0
    doc = json.loads(report.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in evaluate.json"))
    assert doc["trials"] == 1 and doc["mc_ci95"] == [None, None] and doc["mc_rho0"] > 0
