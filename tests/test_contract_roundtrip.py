"""Contract audit: simulate -> identify -> compensate round trips, checked by SPEC's mathematics.

The true robot is read back from truth.json's own chain and evaluated here with
4x4 matrices (test_contract_support), never with the project's kinematics.
"""

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from test_contract_support import (
    document_model,
    document_stations,
    interior_poses,
    predict_rows,
    read_measurement_csv,
    residual_statistics,
    rotation_from_vector_deg,
    run_cli,
    tool_pose,
    vector_from_rotation_deg,
    write_plan,
)

KR270_TOML = Path(model.__file__).parent / "robots" / "kr270.toml"


@pytest.fixture(scope="module")
def kr270_doc():
    return tomllib.loads(KR270_TOML.read_text())


def _run(main, argv):
    status = main([str(a) for a in argv])
    assert status == 0, f"{argv} -> {status}"


@pytest.fixture(scope="module")
def exact(tmp_path_factory, kr270_doc):
    """kr270, 18 poses, 2 stations, 10 % missing, sigma 1e-7 mm: simulate then identify."""
    d = tmp_path_factory.mktemp("exact")
    plan = write_plan(d / "plan.csv", interior_poses(kr270_doc, 18, np.random.default_rng(11)))
    _run(doe_main, ["simulate", plan, "-o", d / "meas.csv", "--truth", d / "truth.json", "--sigma", "1e-7",
                    "--stations", "2", "--missing", "0.1", "--seed", "5"])
    _run(identify_main, [d / "meas.csv", "-o", d / "result.json"])
    return d, json.loads((d / "truth.json").read_text()), json.loads((d / "result.json").read_text())


@pytest.fixture(scope="module")
def noisy(tmp_path_factory, kr270_doc):
    """kr270, 18 poses, sigma 0.01 mm, one station; a held-out set of 10 poses from the same truth."""
    d = tmp_path_factory.mktemp("noisy")
    rng = np.random.default_rng(12)
    plan = write_plan(d / "plan.csv", interior_poses(kr270_doc, 18, rng))
    held = write_plan(d / "held.csv", interior_poses(kr270_doc, 10, rng))
    _run(doe_main, ["simulate", plan, "-o", d / "meas.csv", "--truth", d / "truth.json", "--seed", "8"])
    # Same seed: the truth is drawn before anything that depends on the plan.
    _run(doe_main, ["simulate", held, "-o", d / "held_meas.csv", "--truth", d / "held_truth.json",
                    "--seed", "8"])
    _run(identify_main, [d / "meas.csv", "-o", d / "result.json", "--validate", d / "held_meas.csv"])
    return (d, json.loads((d / "truth.json").read_text()), json.loads((d / "result.json").read_text()),
            json.loads((d / "held_truth.json").read_text()))


# --- simulate then identify recovers the truth -------------------------------------------------------

def test_noise_free_identification_recovers_truth_json_field_by_field(exact):
    _, truth, result = exact
    assert [p["name"] for p in result["parameters"]] == [p["name"] for p in truth["parameters"]]
    for t, r in zip(truth["parameters"], result["parameters"]):
        assert r["nominal"] == t["nominal"]
        assert r["estimate"] == pytest.approx(t["estimate"], abs=1e-6), r["name"]
        assert r["deviation"] == pytest.approx(t["deviation"], abs=1e-6), r["name"]
    assert [s["id"] for s in result["stations"]] == [s["id"] for s in truth["stations"]] == ["S1", "S2"]
    for t, r in zip(truth["stations"], result["stations"]):
        np.testing.assert_allclose(r["translation"], t["translation"], atol=1e-6)
        R_t, R_r = rotation_from_vector_deg(t["rotation"]), rotation_from_vector_deg(r["rotation"])
        assert np.linalg.norm(vector_from_rotation_deg(R_r @ R_t.T)) < 1e-7
    assert [p["point"] for p in result["tool_points"]] == [p["point"] for p in truth["tool_points"]]
    for t, r in zip(truth["tool_points"], result["tool_points"]):
        np.testing.assert_allclose(r["estimate"], t["estimate"], atol=1e-6)
    assert result["converged"] is True
    assert result["residuals"]["after"]["coordinate"]["rms"] < 1e-6


def test_noisy_estimates_lie_within_a_few_std_of_truth(noisy):
    _, truth, result, _ = noisy
    z = []
    for t, r in zip(truth["parameters"], result["parameters"]):
        assert r["name"] == t["name"]
        z.append((r["estimate"] - t["estimate"]) / r["std"])
    for t, r in zip(truth["stations"], result["stations"]):
        assert r["id"] == t["id"]
        z += list((np.array(r["translation"]) - t["translation"]) / r["std"][:3])
        # Small rotation of the estimate relative to the truth, in the tracker frame (SPEC: R_s <- exp R_s).
        dphi = vector_from_rotation_deg(rotation_from_vector_deg(r["rotation"])
                                        @ rotation_from_vector_deg(t["rotation"]).T)
        z += list(dphi / r["std"][3:])
    for t, r in zip(truth["tool_points"], result["tool_points"]):
        assert r["point"] == t["point"]
        z += list((np.array(r["estimate"]) - t["estimate"]) / r["std"])
    z = np.array(z)
    assert z.size == 33
    # Two checks at 5e-4 each (1e-3 together): max |z| over the 33 t(dof) z (Bonferroni), and the
    # Mahalanobis distance of the error with result.json's covariance, d / 33 ~ F(33, dof).
    # Catches a std or covariance written in other units (rad for deg) or unscaled by sigma^2.
    from scipy.stats import f as f_dist

    from thresholds import max_abs_z
    assert np.max(np.abs(z)) < max_abs_z(33, result["dof"], alpha=5e-4), z
    std = np.array([p["std"] for p in result["parameters"]] + [v for s in result["stations"] for v in s["std"]]
                   + [v for p in result["tool_points"] for v in p["std"]])
    C = np.array(result["covariance"]["matrix"])
    err = z * std
    d = float(err @ np.linalg.solve(C, err)) / 33
    lo, hi = f_dist.ppf([2.5e-4, 1 - 2.5e-4], 33, result["dof"])
    assert lo < d < hi, (lo, d, hi)


def test_truth_json_lays_out_like_result_json(noisy):
    _, truth, result, _ = noisy
    assert truth["schema_version"] == 1
    assert truth["robot"] == result["robot"]
    for key in ("parameters", "stations", "tool_points"):
        assert [set(item) for item in truth[key]] == [set(item) for item in result[key]], key
    for p in truth["parameters"]:
        assert p["deviation"] == pytest.approx(p["estimate"] - p["nominal"], abs=1e-12)
        assert p["ci95"] == [p["estimate"], p["estimate"]] and p["std"] == 0.0
    assert truth["sigma"] == 0.01


# --- compensation puts the TRUE robot on the nominal target -------------------------------------------

def _targets(kr270_doc, path, n=5, seed=13):
    q = interior_poses(kr270_doc, n, np.random.default_rng(seed), margin=15.0)
    q[0] = kr270_doc["test_pose"]
    lines = ["id,q1,q2,q3,q4,q5,q6"] + [",".join([f"T{i}"] + [repr(float(v)) for v in qi])
                                        for i, qi in enumerate(q, 1)]
    path.write_text("\n".join(lines) + "\n")
    return q


def _read_corrected(path, n_joints):
    rows = list(csv.DictReader(path.open()))
    q = np.array([[float(r[f"q{k}"]) for k in range(1, n_joints + 1)] for r in rows])
    return rows, q


@pytest.mark.parametrize("position_only", [False, True])
def test_compensated_joints_put_the_true_tcp_on_the_nominal_target(exact, kr270_doc, position_only):
    d, truth, _ = exact
    q = _targets(kr270_doc, d / f"targets{position_only}.csv")
    out = d / f"corrected{position_only}.csv"
    argv = ["compensate", d / f"targets{position_only}.csv", "--result", d / "result.json", "-o", out]
    _run(identify_main, argv + (["--position-only"] if position_only else []))
    rows, qc = _read_corrected(out, 6)
    # Issue 10 on purpose: the header gains dq_max and status.
    assert list(rows[0]) == ["id", "q1", "q2", "q3", "q4", "q5", "q6", "error", "dq_max", "status"]
    assert [r["id"] for r in rows] == [f"T{i}" for i in range(1, 6)]
    nominal_points = np.array(kr270_doc["tool_points"])
    robot_doc, true_dev, true_points = document_model(truth)
    for qi, qci, row in zip(q, qc, rows):
        R_nom, p_nom = tool_pose(kr270_doc, qi, {}, nominal_points)
        R_true, p_true = tool_pose(robot_doc, qci, true_dev, true_points)
        assert np.linalg.norm(p_true - p_nom) < 1e-4
        if not position_only:
            assert np.linalg.norm(vector_from_rotation_deg(R_true @ R_nom.T)) < 1e-6  # deg
        # Uncompensated, the true robot misses the target by the simulated deviations (~mm).
        assert np.linalg.norm(tool_pose(robot_doc, qi, true_dev, true_points)[1] - p_nom) > 0.05
        assert 0 <= float(row["error"]) < 1e-5  # predicted error after a sigma = 1e-7 mm calibration


def test_position_only_changes_the_joints_least(exact, kr270_doc):
    d, _, _ = exact
    q = _targets(kr270_doc, d / "targets_cmp.csv")
    for flag in ([], ["--position-only"]):
        _run(identify_main, ["compensate", d / "targets_cmp.csv", "--result", d / "result.json",
                             "-o", d / f"cmp{len(flag)}.csv"] + flag)
    _, full = _read_corrected(d / "cmp0.csv", 6)
    _, pos = _read_corrected(d / "cmp1.csv", 6)
    assert np.all(np.linalg.norm(pos - q, axis=1) <= np.linalg.norm(full - q, axis=1) + 1e-9)


# --- residuals, sigma, std, ci95 recomputed from the CSV and the identified model ---------------------

def _residuals(doc, csv_path):
    robot_doc, dev, points = document_model(doc)
    q, point, station, xyz = read_measurement_csv(csv_path, 6)
    return xyz - predict_rows(robot_doc, dev, points, document_stations(doc), q, point, station)


def test_after_and_validation_residuals_follow_spec_definitions(noisy):
    d, _, result, held_truth = noisy
    e = _residuals(result, d / "meas.csv")
    mine = residual_statistics(e)
    for kind in ("coordinate", "distance"):
        for stat in ("max", "rms"):
            assert result["residuals"]["after"][kind][stat] == pytest.approx(mine[kind][stat], rel=1e-7)
    after = result["residuals"]["after"]
    assert after["distance"]["rms"] == pytest.approx(np.sqrt(3) * after["coordinate"]["rms"], rel=1e-12)
    # sigma: a-posteriori, residual degrees of freedom 3 n_rows - n_unknowns.
    n_x = len(result["covariance"]["names"])
    dof = e.size - n_x
    assert result["dof"] == dof == 3 * 54 - 33
    assert result["sigma"] == pytest.approx(np.sqrt(np.sum(e ** 2) / dof), rel=1e-7)
    # Validation: held-out rows with the identified stations and tool points (same truth, same station).
    assert held_truth["stations"] == noisy[1]["stations"]
    ev = _residuals(result, d / "held_meas.csv")
    mine = residual_statistics(ev)
    for kind in ("coordinate", "distance"):
        for stat in ("max", "rms"):
            assert result["residuals"]["validation"][kind][stat] == pytest.approx(mine[kind][stat], rel=1e-7)
    assert 0.005 < mine["coordinate"]["rms"] < 0.02  # generalises to about sigma = 0.01 mm
    # Before: nominal geometry with best-fit station and tool; far worse than after.
    assert result["residuals"]["before"]["coordinate"]["rms"] > 20 * after["coordinate"]["rms"]


def _perturbed(state, name, h):
    """State (deviations, points, stations) with unknown ``name`` moved by ``h`` [mm or deg] (SPEC names)."""
    dev, points, stations = state
    dev, points, stations = dict(dev), points.copy(), dict(stations)
    if "." not in name:
        dev[name] += h
    elif name.startswith("t") and name[1:name.index(".")].isdigit():
        points[int(name[1:name.index(".")]) - 1, "xyz".index(name[-1])] += h
    else:
        sid, suffix = name.split(".")
        R, t = stations[sid]
        if suffix.startswith("t"):
            t = t.copy()
            t["xyz".index(suffix[1])] += h
        else:  # small rotation [deg] in the tracker frame: R_s <- exp([dphi]x) R_s
            dphi = np.zeros(3)
            dphi["xyz".index(suffix[1])] = h
            R = rotation_from_vector_deg(dphi) @ R
        stations[sid] = (R, t)
    return dev, points, stations


def _rows(robot_doc, state, data):
    q, point, station, _ = data
    dev, points, stations = state
    return predict_rows(robot_doc, dev, points, stations, q, point, station)


def _jacobian(robot_doc, state, data, names, step=1e-4):
    """d y / d x by central differences of SPEC's measurement model [mm per mm or deg]."""
    cols = [(_rows(robot_doc, _perturbed(state, n, step), data)
             - _rows(robot_doc, _perturbed(state, n, -step), data)).ravel() / (2 * step) for n in names]
    return np.stack(cols, axis=1)


def _state(doc):
    _, dev, points = document_model(doc)
    return dev, points, document_stations(doc)


def test_std_and_ci95_are_the_a_posteriori_covariance_with_student_t(noisy):
    d, _, result, _ = noisy
    names = result["covariance"]["names"]
    H = _jacobian(result["robot"], _state(result), read_measurement_csv(d / "meas.csv", 6), names)
    C = result["sigma"] ** 2 * np.linalg.inv(H.T @ H)
    np.testing.assert_allclose(np.array(result["covariance"]["matrix"]), C, rtol=1e-4,
                               atol=1e-6 * np.sqrt(np.outer(np.diag(C), np.diag(C))).max())
    std = dict(zip(names, np.sqrt(np.diag(C))))
    t95 = stats.t.ppf(0.975, result["dof"])
    for p in result["parameters"]:
        assert p["std"] == pytest.approx(std[p["name"]], rel=1e-4)
        lo, hi = p["ci95"]
        assert lo < p["estimate"] < hi
        assert (hi - lo) / 2 == pytest.approx(t95 * p["std"], rel=1e-9)
        assert (lo + hi) / 2 == pytest.approx(p["estimate"], abs=1e-9)
    for s in result["stations"]:
        np.testing.assert_allclose(s["std"], [std[f"{s['id']}.{k}"] for k in ("tx", "ty", "tz", "rx", "ry", "rz")],
                                   rtol=1e-4)
    for t in result["tool_points"]:
        np.testing.assert_allclose(t["std"], [std[f"t{t['point']}.{k}"] for k in "xyz"], rtol=1e-4)


def test_units_are_mm_and_deg_in_the_chain_order(noisy, kr270_doc):
    _, _, result, _ = noisy
    expected = [(e["param"], "deg" if e["T"].startswith("R") else "mm", float(e.get("value", 0.0)))
                for e in kr270_doc["chain"] if "param" in e]
    assert [(p["name"], p["unit"], p["nominal"]) for p in result["parameters"]] == expected


def test_before_is_the_nominal_robot_with_best_fit_station_and_tool(noisy):
    """Recompute 'before' by Gauss-Newton over station and tool points only, nominal geometry."""
    d, _, result, _ = noisy
    data = read_measurement_csv(d / "meas.csv", 6)
    dev, points, stations = _state(result)
    state = ({n: 0.0 for n in dev}, points, stations)  # start from the identified nuisance
    names = [n for n in result["covariance"]["names"] if "." in n]
    assert len(names) == 6 + 9
    for _ in range(8):
        e = (data[3] - _rows(result["robot"], state, data)).ravel()
        H = _jacobian(result["robot"], state, data, names)
        dx = np.linalg.lstsq(H, e, rcond=None)[0]
        for n, h in zip(names, dx):
            state = _perturbed(state, n, h)
    assert np.max(np.abs(dx)) < 1e-8
    mine = residual_statistics(data[3] - _rows(result["robot"], state, data))
    assert result["residuals"]["before"]["coordinate"]["rms"] == pytest.approx(mine["coordinate"]["rms"],
                                                                                rel=1e-6)
    assert result["residuals"]["before"]["distance"]["rms"] == pytest.approx(mine["distance"]["rms"], rel=1e-6)
    # The max of the optimum is less sharply defined (a flat rms minimum), but close.
    assert result["residuals"]["before"]["coordinate"]["max"] == pytest.approx(mine["coordinate"]["max"],
                                                                                rel=1e-3)


def test_tracker_noise_weights_give_chi2_dof_near_one(tmp_path, kr270_doc):
    plan = write_plan(tmp_path / "plan.csv", interior_poses(kr270_doc, 30, np.random.default_rng(15)))
    noise = "0.02,0.005,2"
    _run(doe_main, ["simulate", plan, "-o", tmp_path / "m.csv", "--tracker-noise", noise, "--seed", "3"])
    _run(identify_main, [tmp_path / "m.csv", "-o", tmp_path / "r.json", "--tracker-noise", noise])
    r = json.loads((tmp_path / "r.json").read_text())
    dof = r["dof"]
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof) / dof
    assert lo < r["chi2_dof"] < hi
    # sigma is the isotropic equivalent: sqrt(mean trace(Sigma_r) / 3) for a well-specified model.
    _, _, _, xyz = read_measurement_csv(tmp_path / "m.csv", 6)
    dist = np.linalg.norm(xyz, axis=1)
    s = 0.005 + 2e-6 * dist
    expected = np.sqrt(np.mean((0.02 ** 2 + 2 * s ** 2) / 3))
    assert r["sigma"] == pytest.approx(expected * np.sqrt(r["chi2_dof"]), rel=0.02)


def test_compensate_error_column_is_the_covariance_propagated_to_the_tcp(noisy, kr270_doc, capsys):
    """error = sqrt(trace(J C J^T)), J = d TCP / d x at the corrected joints, the TCP moving with the points."""
    d, _, result, _ = noisy
    q = _targets(kr270_doc, d / "targets_err.csv", n=3, seed=16)
    status, out, err = run_cli(identify_main, ["compensate", d / "targets_err.csv", "--result",
                                               d / "result.json"], capsys)
    assert status == 0, err
    rows = list(csv.DictReader(out.splitlines()))  # no -o: the CSV alone on stdout
    assert [r["id"] for r in rows] == ["T1", "T2", "T3"]
    qc = np.array([[float(r[f"q{k}"]) for k in range(1, 7)] for r in rows])
    names = result["covariance"]["names"]
    C = np.array(result["covariance"]["matrix"])
    state = _state(result)
    for qci, row in zip(qc, rows):
        def tcp(name, h):
            dev, points, _ = _perturbed(state, name, h)
            return tool_pose(result["robot"], qci, dev, points)[1]
        J = np.stack([(tcp(n, 1e-4) - tcp(n, -1e-4)) / 2e-4 for n in names], axis=1)
        assert float(row["error"]) == pytest.approx(np.sqrt(np.trace(J @ C @ J.T)), rel=1e-3, abs=2e-6)
    # At the test pose (row T1) the predicted error is the design criterion: rho0 of the plan that
    # produced the data, with the sigma the fit estimated (doe's eq. 34 at the nominal geometry,
    # against identify's covariance at the estimate: equal to first order in the deviations,
    # 0.5 mm / 1 m and 0.03 deg: measured 0.03 %, allowed 0.5 %).  Catches an error column from the wrong
    # covariance block, without the a-posteriori scale, or at the uncorrected joints' TCP.
    from doe.evaluate import predicted_rho0
    from doe.plan import read_plan
    robot = model.load_robot("kr270")
    rho0 = predicted_rho0(robot, read_plan(d / "plan.csv", robot), robot.test_pose[None], result["sigma"])
    assert float(rows[0]["error"]) == pytest.approx(rho0, rel=0.005), (rows[0]["error"], rho0)
    assert np.all(np.abs(qc - q) < 1.0)  # corrections of a sub-mm, sub-0.1-deg robot are small
