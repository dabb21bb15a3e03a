"""Issue 15, "Mistakes absorbed as a converged calibration": each mistake of the audit, simulated on
kr270 data (8 random poses, 3 points, 0.01 mm noise), ends in exit 2 with one stderr line naming
the likely cause and nothing written; ``--accept-implausible`` keeps the fit, marked
``plausible: false``. A real robot's joint offsets of 1.1-2.0 deg (IRB 120) pass; a sigma far above
the tracker noise is only a warning; compensation refuses a non-converged or implausible result.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

import model
from doe.simulate import simulate
from identify.__main__ import main as identify_main
from identify.measurements import measurements_to_csv
from identify.plausibility import data_length_scale
from test_contract_support import listing, run_cli

KR270 = model.load_robot("kr270")


def _poses(rng, n=8):
    lim = KR270.joint_limits
    return rng.uniform(lim[:, 0] + 10.0, lim[:, 1] - 10.0, size=(n, KR270.n_joints))


@pytest.fixture(scope="module")
def clean():
    m, truth = simulate(KR270, _poses(np.random.default_rng(3)), rng=np.random.default_rng(5))
    return m


def _swap_points(m, a, b):
    return replace(m, point=np.where(m.point == a, b, np.where(m.point == b, a, m.point)))


def _moved_tracker_without_station_column():
    m, _ = simulate(KR270, _poses(np.random.default_rng(3)), rng=np.random.default_rng(5), stations=2)
    return replace(m, station=np.zeros_like(m.station), station_ids=("S1",), has_station_column=False)


# (audit case, data maker, words the error line must contain)
MISTAKES = [
    ("coordinates in cm", lambda m: replace(m, xyz=m.xyz * 0.1), ["--length-unit cm", "0.1"]),
    ("coordinates in inches", lambda m: replace(m, xyz=m.xyz / 25.4), ["--length-unit in"]),
    ("coordinates scaled x2", lambda m: replace(m, xyz=m.xyz * 2.0), ["2.00", "times the robot model"]),
    ("q4 and q6 directions flipped", lambda m: replace(m, q=m.q * np.array([1, 1, 1, -1, 1, -1])),
     ["not a plausible calibration", "direction"]),
    ("point labels 1 and 2 swapped", lambda m: _swap_points(m, 1, 2), ["points 1 and 2 look swapped"]),
    ("header q2,q1 swapped", lambda m: replace(m, q=m.q[:, [1, 0, 2, 3, 4, 5]]),
     ["not a plausible calibration", "joint columns"]),
    ("x and y swapped", lambda m: replace(m, xyz=m.xyz[:, [1, 0, 2]]), ["not a plausible calibration", "x/y"]),
    ("moved tracker, no station column", lambda m: _moved_tracker_without_station_column(),
     ["not a plausible calibration", "station column"]),
]


@pytest.mark.parametrize("case,make,words", MISTAKES, ids=[c for c, _, _ in MISTAKES])
def test_audit_mistake_is_exit_2_naming_the_cause_and_writes_nothing(case, make, words, clean, tmp_path,
                                                                      capsys):
    path = tmp_path / "in" / "meas.csv"
    path.parent.mkdir()
    path.write_text(measurements_to_csv(make(clean)))
    out = tmp_path / "out"
    out.mkdir()
    status, stdout, err = run_cli(identify_main, [path, "-o", out / "result.json"], capsys)
    assert status == 2, err
    # One error line (last; a warning on the way there, such as joints outside their limits, may precede).
    lines = [line for line in err.splitlines() if ": error: " in line]
    assert len(lines) == 1 and err.splitlines()[-1] == lines[0], err
    assert lines[0].startswith("python -m identify: error: ") and "Traceback" not in err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert listing(out) == [] and stdout == ""


@pytest.mark.parametrize("variant", ["robot file collinear, tool not", "tool collinear, robot file not"])
def test_collinear_points_that_are_not_the_robot_files_are_refused(variant, clean, tmp_path, capsys):
    collinear = KR270.tool_points.copy()
    collinear[2] = 0.5 * (collinear[0] + collinear[1])
    robot_doc = model.robot_file.robot_to_dict(KR270.replace(tool_points=collinear,
                                                             tcp=collinear.mean(axis=0)))
    robot_path = tmp_path / "collinear.toml"
    robot_path.write_text(model.robot_file.dump_robot_toml(model.robot_file.robot_from_dict(robot_doc)))
    if variant.startswith("robot file"):
        m, robot_arg = clean, robot_path
    else:
        m, _ = simulate(model.load_robot(robot_path), _poses(np.random.default_rng(3)),
                        rng=np.random.default_rng(5))
        robot_arg = "kr270"
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(m))
    status, _, err = run_cli(identify_main, [path, "--robot", robot_arg, "-o", tmp_path / "r.json"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "robot file" in err, err
    assert not (tmp_path / "r.json").exists()


def test_accept_implausible_keeps_the_fit_with_a_warning_and_plausible_false(clean, tmp_path, capsys):
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(_swap_points(clean, 1, 2)))
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json", "--accept-implausible"], capsys)
    assert status == 0, err
    assert any("warning: IMPLAUSIBLE" in line and "--accept-implausible" in line for line in err.splitlines())
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["plausible"] is False and doc["plausibility"]["problems"]
    # ... and compensation refuses it up front, naming why.
    targets = tmp_path / "t.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n76.7,-56.9,89.3,45.1,76.0,57.2\n")
    status, _, err = run_cli(identify_main, ["compensate", targets, "--result", tmp_path / "r.json",
                                             "-o", tmp_path / "c.csv"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "plausible: false" in err, err
    assert not (tmp_path / "c.csv").exists()


def test_real_robot_joint_offsets_of_1_to_2_deg_pass(tmp_path, capsys):
    # IRB 120-like: joint zero offsets of 1.1-2.0 deg identified on a real data set must not be refused.
    deviations = {"dq2": 1.5, "dq3": -2.0, "dq4": 1.1, "dq5": 1.8, "px2": 0.8, "phix2": 0.05}
    q = _poses(np.random.default_rng(8))
    m, _ = simulate(KR270, q, rng=np.random.default_rng(9), deviation_std=(0.0, 0.0))
    y = KR270.positions(q, deviations)  # replace the zero-deviation robot by the offset one, same stations
    y0 = KR270.positions(q)
    R, t = next(iter(_station(m, KR270, q)))
    xyz = m.xyz + ((y - y0)[m.config, m.point - 1]) @ R.T
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(replace(m, xyz=xyz)))
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    assert status == 0, err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["plausible"] is True
    found = {p["name"]: p["deviation"] for p in doc["parameters"]}
    assert found["dq3"] == pytest.approx(-2.0, abs=0.01) and found["dq2"] == pytest.approx(1.5, abs=0.01)


def _station(m, robot, q):
    """The station's (R, t) that maps the simulated robot's points onto the measurements (rigid fit)."""
    from model.tool import rigid_fit

    return [rigid_fit(robot.positions(q)[m.config, m.point - 1], m.xyz)]


def test_sigma_far_above_the_tracker_is_a_warning_pointing_to_compare(tmp_path, capsys):
    # Heavy robots fit at 0.1-0.2 mm with a 0.01 mm tracker (the paper's 0.17 mm): exit 0, one warning.
    m, _ = simulate(KR270, _poses(np.random.default_rng(3), 30), rng=np.random.default_rng(6), sigma=0.17)
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(m))
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    assert status == 0, err
    warned = [line for line in err.splitlines() if "identify compare" in line]
    assert len(warned) == 1 and "warning" in warned[0]
    assert json.loads((tmp_path / "r.json").read_text())["plausible"] is True


@pytest.mark.parametrize("edit,words", [
    (lambda doc: doc.update(converged=False), ["did not converge"]),
    (lambda doc: [p.update(deviation=p["deviation"] - 180.0, estimate=p["estimate"] - 180.0,
                           ci95=[p["ci95"][0] - 180.0, p["ci95"][1] - 180.0])
                  for p in doc["parameters"] if p["name"] == "dq4"], ["dq4", "plausible"]),
])
def test_compensation_refuses_a_bad_result_up_front(edit, words, clean, tmp_path, capsys):
    # Audit (issue 13): a result of a fit that did not converge, or of "another robot" (absurd
    # deviations, as a result.json written before the plausibility checks can hold), used to fail on
    # the first target with joints like q1 = -6382 deg and exit 1.
    meas = tmp_path / "meas.csv"
    meas.write_text(measurements_to_csv(clean))
    assert run_cli(identify_main, [meas, "-o", tmp_path / "r.json"], capsys)[0] == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    edit(doc)
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    targets = tmp_path / "t.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n76.7,-56.9,89.3,45.1,76.0,57.2\n")
    status, _, err = run_cli(identify_main, ["compensate", targets, "--result", tmp_path / "bad.json",
                                             "-o", tmp_path / "c.csv"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "bad.json" in err, err
    for word in words:
        assert word in err, (word, err)
    assert not (tmp_path / "c.csv").exists()


def test_length_scale_ignores_point_labels_and_stations(clean):
    # The estimate is a ratio of sums of in-configuration distances: relabelling permutes the terms.
    s = data_length_scale(clean, KR270)
    assert s == pytest.approx(1.0, abs=0.01)
    assert data_length_scale(_swap_points(clean, 1, 3), KR270) == pytest.approx(s, rel=1e-12)
    assert data_length_scale(replace(clean, xyz=clean.xyz / 25.4), KR270) == pytest.approx(s / 25.4, rel=1e-12)


def test_export_refuses_a_result_that_did_not_converge(clean, tmp_path, capsys):
    # An absurd geometry must not become a robot file either (issue 15: never accept a mistake).
    meas = tmp_path / "meas.csv"
    meas.write_text(measurements_to_csv(clean))
    assert run_cli(identify_main, [meas, "-o", tmp_path / "r.json"], capsys)[0] == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    doc["converged"] = False
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    status, _, err = run_cli(identify_main, ["export", tmp_path / "bad.json", "--format", "toml",
                                             "-o", tmp_path / "robot.toml"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "did not converge" in err, err
    assert not (tmp_path / "robot.toml").exists()


def test_accepted_unit_mistake_is_fitted_and_marked(clean, tmp_path, capsys):
    # --accept-implausible applies to the length scale too: fitted as given, marked, scale reported.
    path = tmp_path / "cm.csv"
    path.write_text(measurements_to_csv(replace(clean, xyz=clean.xyz * 0.1)))
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json", "--accept-implausible"], capsys)
    assert status == 0, err
    assert any("IMPLAUSIBLE" in line and "--length-unit cm" in line for line in err.splitlines()), err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["plausible"] is False and doc["plausibility"]["length_scale"] == pytest.approx(0.1, rel=0.01)
