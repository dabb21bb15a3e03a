"""Regressions found by using the commands together, as a calibration engineer would (audit)."""
import dataclasses
import json

import numpy as np
import pytest

import model
from identify import measurements_to_csv
from identify.__main__ import main as identify_main
from test_identify_support import simulate_measurements

PNG = b"\x89PNG\r\n\x1a\n"


def _data_with_a_gross_error(tmp_path, with_id=False):
    robot = model.load_robot("kr270")
    m, _ = simulate_measurements(robot, np.random.default_rng(7), n_configs=18, sigma=0.01)
    xyz = m.xyz.copy()
    xyz[10, 0] += 3.0          # one SMR off its nest by 3 mm: far beyond any threshold at 0.01 mm noise
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(dataclasses.replace(m, xyz=xyz)))
    if with_id:
        return path, f"{m.config_ids[m.config[10]]}:{int(m.point[10])}"
    return path, m.n_rows


def test_plots_with_an_excluded_gross_error(tmp_path, capsys):
    """--plots after outlier exclusion drew the residuals of the kept rows against every row's
    config (ValueError: x and y must have same first dimension, a traceback with exit 1)."""
    path, n_rows = _data_with_a_gross_error(tmp_path)
    plots = tmp_path / "plots"
    assert identify_main([str(path), "-o", str(tmp_path / "r.json"), "--plots", str(plots)]) == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    assert [o["excluded"] for o in doc["outliers"]] == [True] and doc["measurements"]["rows"] == n_rows - 1
    pngs = sorted(plots.iterdir())
    assert len(pngs) == 2 and all(p.read_bytes()[:8] == PNG for p in pngs)


def test_target_rho0_prints_the_written_plan_like_design_json(tmp_path, capsys):
    """With --target-rho0 the terminal showed only the starting N's plan and comparisons (planar2r:
    N = 2) while plan.csv and design.json hold the reported N's (N = 6): the last plan, rho0 and
    comparison lines printed must be those of design.json."""
    from doe.__main__ import main as doe_main

    report = tmp_path / "design.json"
    assert doe_main(["design", "--robot", "planar2r", "--test-pose=-45,20", "--measurements", "2", "--sigma", "1",
                     "--candidates", "400", "--target-rho0", "0.5", "-o", str(tmp_path / "plan.csv"),
                     "--report", str(report)]) == 0
    out = capsys.readouterr().out.splitlines()
    doc = json.loads(report.read_text())
    assert doc["measurements"] == doc["target"]["measurements"] != 2

    def last(prefix):
        return [line for line in out if line.startswith(prefix)][-1]

    assert last("plan: ").startswith(f"plan: {doc['measurements']} measurements on {doc['poses']} distinct")
    assert last("rho0 = ").startswith(f"rho0 = {doc['rho0']:.6g} mm")
    assert last("comparison: ") == (f"comparison: random plans {doc['random_rho0']:.6g} mm (median of 100), "
                                    f"D-optimal plan {doc['d_optimal_rho0']:.6g} mm")


def test_compare_exclude_leaves_out_what_identify_excluded(tmp_path, capsys):
    """compare fits with --outliers off, so a gross error identify would exclude entered every model
    (here its held-out prediction, ~3 mm, was the CV max). --exclude leaves it out: the geometric
    model's fit RMS is then exactly identify's distance RMS on the same rows (--outliers off)."""
    path, point = _data_with_a_gross_error(tmp_path, with_id=True)
    common = [str(path), "--models", "geometric", "--cv", "3"]
    assert identify_main(["compare", *common, "-o", str(tmp_path / "with.json")]) == 0
    assert identify_main(["compare", *common, "--exclude", point, "-o", str(tmp_path / "without.json")]) == 0
    assert identify_main([str(path), "--outliers", "off", "--exclude", point, "-o", str(tmp_path / "r.json")]) == 0
    capsys.readouterr()
    (with_error,) = json.loads((tmp_path / "with.json").read_text())["models"]
    doc = json.loads((tmp_path / "without.json").read_text())
    (without,) = doc["models"]
    fit = json.loads((tmp_path / "r.json").read_text())["residuals"]["after"]["distance"]["rms"]
    assert with_error["cv_max"] > 1.0 and without["cv_max"] < 0.2     # 0.01 mm noise: 0.2 mm is 20 sigma
    assert without["fit_rms"] == pytest.approx(fit, rel=1e-6) and doc["exclude"] == [point]



def test_compensate_names_the_first_row_that_cannot_be_corrected():
    """Without keep_going the error named row 3 (q5 = 130 deg, out of limits) of a program whose
    row 2 (q5 = 0.05 deg, the wrist singularity) was already refused: the checks ran by kind, not
    by row, so fixing the named row only revealed an earlier one on the next run."""
    from identify.compensate import CalibratedModel, TargetError, compensate

    robot = model.load_robot("kr270")
    calibrated = CalibratedModel(robot, robot.deviation_vector({"dq2": 0.05}), robot.tool_points.copy())
    q = np.array([[76.7, -56.9, 89.3, 45.1, 76.0, 57.2], [10, -60, 90, 30, 0.05, 20], [10, -60, 90, 30, 130, 20]])
    try:
        compensate(calibrated, q)
    except TargetError as e:
        assert "target 2: " in str(e) and "singularity" in str(e), str(e)
    else:
        raise AssertionError("rows 2 and 3 cannot be corrected")
    kept = compensate(calibrated, q, keep_going=True)
    assert kept.status[0] == "ok" and "singularity" in kept.status[1] and "joint limits" in kept.status[2]


def test_too_many_folds_with_a_pose_column_says_how_poses_were_counted(tmp_path, capsys):
    """With a `pose` column the poses are its values (18 configs, 9 poses here), yet the error said
    'repeats within 0.01 deg count once', which does not explain why 18 configs are 9 poses."""
    robot = model.load_robot("kr270")
    m, _ = simulate_measurements(robot, np.random.default_rng(3), n_configs=18, sigma=0.01)
    header, *rows = measurements_to_csv(m).splitlines()
    rows = [r for r in rows if not r.startswith("#")]
    path = tmp_path / "meas.csv"
    path.write_text("\n".join([header + ",pose"] + [f"{r},P{(int(r.split(',')[0].lstrip('c')) + 1) // 2}"
                                                     for r in rows]) + "\n")
    assert identify_main([str(path), "-o", str(tmp_path / "r.json"), "--cv", "10"]) == 2
    err = capsys.readouterr().err
    assert "only 9 distinct poses (configs sharing a pose column value count once); use --cv 9" in err, err


def test_design_json_records_the_printed_notes(tmp_path, capsys):
    """Notes (a tracker placement left out, candidates dropped as infeasible) were only printed:
    design.json, which the HTML and later readers use, did not say that a --tracker given was not
    used, nor which candidates were left out."""
    from doe.__main__ import main as doe_main

    cands = tmp_path / "c.csv"
    cands.write_text("q1,q2\n-45,20\n10,30\n-100,80\n50,-60\n120,100\n-150,-100\n30,170\n179.5,10\n")
    report = tmp_path / "design.json"
    assert doe_main(["design", "--robot", "planar2r", "--test-pose=-45,20", "--measurements", "4", "--sigma", "1",
                     "--candidates-file", str(cands), "-o", str(tmp_path / "p.csv"), "--report", str(report)]) == 0
    printed = [line[len("note: "):] for line in capsys.readouterr().out.splitlines() if line.startswith("note: ")]
    notes = json.loads(report.read_text())["notes"]
    assert notes == printed and any("candidate 8: q1 = 179.5" in n for n in notes), notes


def test_full_stdout_suggests_minus_o_only_where_it_helps(capsys, monkeypatch):
    """`> /dev/full` said "give an output file with -o" also to commands that have no -o (model
    show) or were given one (identify -o r.json), where stdout held only the summary."""
    import errno
    import io
    import sys

    from model.__main__ import main as model_main

    class FullStdout(io.RawIOBase):
        def writable(self):
            return True

        def write(self, b):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(io.BufferedWriter(FullStdout(), 64)))
    assert model_main(["show", "kr270"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "standard output" in err and "-o" not in err, err


def test_model_errors_name_the_subcommand(tmp_path, capsys):
    """`python -m model import` errors began "python -m model: error:", unlike every other
    subcommand ("python -m doe design: error:", "python -m identify compare: error:")."""
    from model.__main__ import main as model_main

    assert model_main(["import", str(tmp_path / "nope.urdf"), "--tool", str(tmp_path / "t.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m model import: error: ") and len(err.splitlines()) == 1, err


def test_export_names_the_nongeometric_terms_and_refuses_urdf_with_toml(tmp_path, capsys):
    """URDF export of a gravity-only model said "gravity compliance, joint harmonics" whatever the model
    had; `--format toml --urdf X` ignored X silently (the engineer may think the TOML was built from it)."""
    from doe.plan import Plan
    from doe.simulate import simulate, truth_document

    robot = model.load_robot("kr270")
    plan = Plan(np.array([[76.7, -56.9, 89.3, 45.1, 76.0, 57.2], [0.0, -90.0, 90.0, 0.0, 45.0, 0.0]]),
                np.array([1, 1]))
    _, truth = simulate(robot, plan, rng=np.random.default_rng(0))
    document = json.loads(json.dumps(truth_document(truth)))
    document["robot"]["nongeometric"] = {"gravity": [2, 3]}
    path = tmp_path / "r.json"
    path.write_text(json.dumps(document))
    assert identify_main(["export", str(path), "--format", "urdf", "-o", str(tmp_path / "x.urdf")]) == 2
    err = capsys.readouterr().err
    assert "(gravity compliance of joint(s) 2, 3)" in err and "harmonics" not in err, err
    assert identify_main(["export", str(path), "--format", "toml", "--urdf", str(tmp_path / "s.urdf"),
                          "-o", str(tmp_path / "x.toml")]) == 2
    assert "only --format urdf edits a URDF" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists() and not (tmp_path / "x.urdf").exists()
