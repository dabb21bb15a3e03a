"""``python -m doe design``: files, summary, trade-off, target, one-line errors."""

import json
import re

import numpy as np
import pytest

from doe.__main__ import main
from doe.information import plan_rho0
from doe.plan import read_plan
from model import load_robot
from model.unknowns import Unknowns

PLANAR = ["design", "--robot", "planar2r", "--test-pose=-45,20", "--measurements", "2",
          "--sigma", "1", "--candidates", "400"]


def outputs(tmp_path):
    return tmp_path / "plan.csv", tmp_path / "design.json"


def run_ok(argv, tmp_path, capsys):
    plan, report = outputs(tmp_path)
    status = main(argv + ["-o", str(plan), "--report", str(report)])
    out = capsys.readouterr()
    assert status == 0, out.err
    return plan, report, out.out


def test_planar_design_writes_plan_and_report(tmp_path, capsys):
    plan_path, report_path, out = run_ok(PLANAR, tmp_path, capsys)
    robot = load_robot("planar2r")
    plan = read_plan(plan_path, robot)
    doc = json.loads(report_path.read_text())
    assert doc["schema_version"] == 1
    assert doc["measurements"] == plan.measurements == 2 and doc["poses"] == plan.poses
    assert doc["criterion"] == "test-pose" and doc["sigma"] == 1.0 and doc["candidates"] == 400
    # eq. (41): rho0 = sqrt((1 + sin 20 deg) / 2); the file's plan has that rho0.
    assert doc["rho0"] == pytest.approx(np.sqrt((1 + np.sin(np.radians(20))) / 2), rel=1e-3)
    again = plan_rho0(robot, plan.q, plan.repeats, Unknowns.build(robot), [[-45.0, 20.0]], 1.0)
    assert doc["rho0"] == pytest.approx(again, rel=1e-5)            # 6 decimals in the CSV
    assert doc["d_optimal_rho0"] == pytest.approx(1.0, rel=1e-3)
    assert doc["random_rho0"] > doc["rho0"] and doc["efficiency"] >= 0.999
    assert "rho0 =" in out and "D-optimal plan" in out and "random plans" in out


def test_tradeoff_and_target_on_planar(tmp_path, capsys):
    _, report, out = run_ok(PLANAR + ["--tradeoff", "--target-rho0", "0.5"], tmp_path, capsys)
    doc = json.loads(report.read_text())
    assert [row["poses"] for row in doc["tradeoff"]] == [1, 2]
    assert "1 x 2" in out and "2 x 1" in out
    # rho0(N) = sqrt(2 / N) * 0.81915 mm on the closed form, <= 0.5 mm from N = 6.
    assert doc["target"]["measurements"] == int(np.ceil(2 * (np.sqrt((1 + np.sin(np.radians(20))) / 2)
                                                            / 0.5) ** 2))
    assert doc["target"]["achieved_rho0"] <= 0.5
    assert "reached with N = 6" in out


def test_candidates_file_and_fixed_poses(tmp_path, capsys):
    rng = np.random.default_rng(0)
    q = np.c_[rng.uniform(-180, 180, 60), rng.uniform(-180, 180, 60)]
    cand = tmp_path / "cand.csv"
    cand.write_text("q1,q2\n" + "\n".join(f"{a:.6f},{b:.6f}" for a, b in q) + "\n")
    argv = [a for a in PLANAR if a not in ("--candidates", "400")]
    argv[argv.index("2")] = "5"
    plan_path, report, _ = run_ok(argv + ["--candidates-file", str(cand), "--poses", "2"], tmp_path, capsys)
    plan = read_plan(plan_path, load_robot("planar2r"))
    doc = json.loads(report.read_text())
    # The default 2 deg joint margin leaves out the candidates within 2 deg of +-180.
    inside = int(np.sum(np.all(np.abs(np.round(q, 6)) <= 178.0, axis=1)))
    assert inside < 60
    assert doc["candidates"] == inside and doc["poses"] == 2 and plan.repeats.tolist() == [3, 2]


def run_error(argv, tmp_path, capsys):
    plan, report = outputs(tmp_path)
    status = main(argv + ["-o", str(plan), "--report", str(report)])
    err = capsys.readouterr().err
    assert status == 2
    assert len(err.strip().splitlines()) == 1, err
    assert not plan.exists() and not report.exists()
    return err


@pytest.mark.parametrize("extra, pattern", [
    (["--poses", "4"], r"--poses 4 is too few: each pose adds at most 6 to the rank.* 33 unknowns need "
                       r"at least 5 distinct pose"),
    (["--measurements", "4"], r"--measurements 4 is too few: .*at least 5 distinct pose"),
    (["--measurements", "6", "--poses", "7"], r"--poses 7 exceeds --measurements 6"),
    (["--sigma", "-1"], r"--sigma -1"),
    (["--candidates", "0"], r"--candidates 0"),
    (["--test-pose=1,2,3"], r"expected 6 joint values"),
    (["--fix", "px9"], r"unknown parameter 'px9'"),
    (["--known", "tools"], r"--known 'tools'"),
    (["--candidates-file", "/nonexistent/c.csv"], r"no such candidates file"),
    (["--target-rho0", "0"], r"--target-rho0 0"),
    (["--candidates", "3"], r"error: --candidates 3: 3 candidate poses cannot identify the 33 unknowns "
                            r"\(rank 21 of 33\): .*at least 5 distinct pose\(s\); raise --candidates$"),
    (["--test-pose=0,10,0,0,0,0"], r"error: test pose 1: target q2 = 10\.000000 outside the joint limits "
                                   r"\[-145, 0\]$"),
])
def test_kr270_user_errors(tmp_path, capsys, extra, pattern):
    err = run_error(["design"] + extra, tmp_path, capsys)
    assert re.search(pattern, err), err


def test_unidentifiable_model_is_a_user_error(tmp_path, capsys):
    # planar2r with base and tool unknown: one point cannot tell them from the link lengths.
    err = run_error(["design", "--robot", "planar2r", "--known", "none", "--candidates", "50"],
                    tmp_path, capsys)
    assert "no plan can identify" in err


def test_missing_output_directory(tmp_path, capsys):
    status = main(PLANAR + ["-o", str(tmp_path / "no" / "plan.csv"), "--report", str(tmp_path / "d.json")])
    err = capsys.readouterr().err
    assert status == 2 and "does not exist" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d.json").exists()


def test_degenerate_candidates_file_names_the_file_and_the_unknowns(tmp_path, capsys):
    # q2 = 0 everywhere: the point is at R(q1) (px1 + px2) e_x, only px1 + px2 is seen.
    cand = tmp_path / "cand.csv"
    cand.write_text("q1,q2\n" + "".join(f"{a:.3f},0\n" for a in np.linspace(-170, 170, 20)))
    argv = [a for a in PLANAR if a not in ("--candidates", "400")]
    err = run_error(argv + ["--candidates-file", str(cand)], tmp_path, capsys)
    assert re.search(r"error: .*cand\.csv: the 20 candidate poses cannot identify px1, px2: .*"
                     r"\[(\+1\.00\*px1 -1\.00\*px2|\+1\.00\*px2 -1\.00\*px1)\]", err), err


def test_design_and_evaluate_reject_a_test_pose_alike(tmp_path, capsys):
    plan = tmp_path / "given.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,45,1\n2,30,-45,1\n")
    status = main(["evaluate", str(plan), "--robot", "planar2r", "--test-pose=0,200"])
    evaluate_err = capsys.readouterr().err
    assert status == 2
    err = run_error(["design", "--robot", "planar2r", "--test-pose=0,200", "--measurements", "2"], tmp_path,
                    capsys)
    message = "error: test pose 1: target q2 = 200.000000 outside the joint limits [-180, 180]"
    assert evaluate_err.strip() == f"python -m doe evaluate: {message}"
    assert err.strip() == f"python -m doe design: {message}"


def test_candidates_file_in_radians_is_an_error_naming_angle_unit_rad(tmp_path, capsys):
    rng = np.random.default_rng(4)
    q = rng.uniform(-3.1, 3.1, (40, 2))                  # radians, within the limits in deg
    cand = tmp_path / "cand_rad.csv"
    cand.write_text("q1,q2\n" + "\n".join(f"{a:.6f},{b:.6f}" for a, b in q) + "\n")
    argv = [a for a in PLANAR if a not in ("--candidates", "400")]
    plan, report = outputs(tmp_path)
    status = main(argv + ["--candidates-file", str(cand), "-o", str(plan), "--report", str(report)])
    err = capsys.readouterr().err
    assert status == 2 and not plan.exists() and not report.exists()
    lines = err.splitlines()
    assert len(lines) == 1 and re.fullmatch(rf"python -m doe design: error: {re.escape(str(cand))}: every "
                                            r"revolute joint value lies within \+-2 pi \(largest [0-9.]+\): they "
                                            r"look like radians; give --angle-unit rad .*", lines[0]), err
    # With the flag they are converted on reading (the flag covers --test-pose too).
    argv_rad = [a if a != "--test-pose=-45,20" else "--test-pose=-0.785398,0.349066" for a in argv]
    status = main(argv_rad + ["--candidates-file", str(cand), "--angle-unit", "rad", "-o", str(plan),
                              "--report", str(report)])
    assert status == 0 and capsys.readouterr().err == ""
    # The same poses in degrees are not warned about.
    deg = tmp_path / "cand_deg.csv"
    deg.write_text("q1,q2\n" + "\n".join(f"{a:.6f},{b:.6f}" for a, b in np.degrees(q)) + "\n")
    status = main(argv + ["--candidates-file", str(deg), "-o", str(plan), "--report", str(report)])
    assert status == 0 and capsys.readouterr().err == ""


def test_failed_report_write_leaves_the_previous_plan_as_it_was(tmp_path, capsys, monkeypatch):
    import model.cli_support as cli
    from doe.__main__ import main as doe_main
    from model.errors import UserError

    plan, report = tmp_path / "plan.csv", tmp_path / "design.json"
    plan.write_text("an older plan\n")
    real = cli.write_text_atomic

    def failing(path, text):
        if str(path) == str(report):
            raise UserError(f"{path}: cannot write (disk full)")
        real(path, text)

    monkeypatch.setattr(cli, "write_text_atomic", failing)
    status = doe_main(["design", "--robot", "planar2r", "--measurements", "2", "--candidates", "200",
                       "-o", str(plan), "--report", str(report)])
    assert status == 2 and "disk full" in capsys.readouterr().err
    assert plan.read_text() == "an older plan\n" and not report.exists()


def test_refinement_line_does_not_read_as_an_improvement_of_rho0_when_it_worsened(capsys):
    # Audit: with --criterion E the refinement improves E and may raise rho0; the line said
    # "refined in joint space from 0.0427 mm" beside rho0 = 0.0701 mm.  Notes are said once.
    from types import SimpleNamespace

    from doe.design_command import plan_lines

    base = dict(plan=SimpleNamespace(repeats=np.array([3, 3])), measurements=6, poses=2, bound=0.01,
                random_rho0=0.1, d_optimal_rho0=0.05, refined=True,
                plan_criteria={"D": 0.0, "A": 1.0, "E": 1.0, "condition": 10.0})
    worse = plan_lines(SimpleNamespace(**base, rho0=0.07, unrefined_rho0=0.04, criterion="E"))[1]
    assert "refined in joint space for the E criterion; rho0 was 0.04 mm before" in worse
    better = plan_lines(SimpleNamespace(**base, rho0=0.03, unrefined_rho0=0.04, criterion="test-pose"))[1]
    assert "refined in joint space from 0.04 mm" in better
