"""Contract audit, SPEC Reports: result.json, truth.json and evaluate.json fields, types and units;
evaluate's rho0 against SPEC's formula recomputed by finite differences of the chain."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from test_contract_support import (
    KR270_PARAMETERS,
    document_model,
    independent_rho0,
    interior_poses,
    read_plan_csv,
    run_cli,
    tool_in_flange,
    write_plan,
)

ROBOTS = Path(model.__file__).parent / "robots"
RESIDUALS = {"coordinate": {"max", "rms"}, "distance": {"max", "rms"}}
PARAMETER_FIELDS = {"name", "unit", "nominal", "estimate", "deviation", "std", "ci95", "at_bound"}


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _vector(v, n):
    return isinstance(v, list) and len(v) == n and all(_number(x) for x in v)


@pytest.fixture(scope="module")
def kr270_doc():
    return tomllib.loads((ROBOTS / "kr270.toml").read_text())


@pytest.fixture(scope="module")
def files(tmp_path_factory, kr270_doc):
    d = tmp_path_factory.mktemp("reports")
    rng = np.random.default_rng(31)
    write_plan(d / "plan.csv", interior_poses(kr270_doc, 9, rng), repeats=np.array([2] * 9))
    assert doe_main(["simulate", str(d / "plan.csv"), "-o", str(d / "meas.csv"), "--truth",
                     str(d / "truth.json"), "--stations", "2", "--missing", "0.2", "--seed", "4"]) == 0
    assert identify_main([str(d / "meas.csv"), "-o", str(d / "result.json")]) == 0
    return d


def check_residual_block(block):
    assert {k: set(v) for k, v in block.items() if k in RESIDUALS} == RESIDUALS
    for kind in RESIDUALS:
        assert _number(block[kind]["max"]) and _number(block[kind]["rms"])
        assert 0 <= block[kind]["rms"] <= block[kind]["max"]


def test_result_json_has_spec_fields_with_spec_types(files, kr270_doc):
    doc = json.loads((files / "result.json").read_text())
    assert doc["schema_version"] == 1
    assert doc["robot"]["schema_version"] == 1 and doc["robot"]["name"] == "kr270"
    assert doc["robot"]["chain"] == kr270_doc["chain"]  # the robot file's content, nominal
    assert [p["name"] for p in doc["parameters"]] == KR270_PARAMETERS
    for p in doc["parameters"]:
        assert PARAMETER_FIELDS <= set(p), p
        assert p["unit"] == ("deg" if p["name"].startswith(("dq", "phi")) else "mm")
        assert all(_number(p[k]) for k in ("nominal", "estimate", "deviation", "std"))
        assert p["deviation"] == pytest.approx(p["estimate"] - p["nominal"], abs=1e-9)
        assert _vector(p["ci95"], 2) and p["ci95"][0] < p["estimate"] < p["ci95"][1]
        assert p["std"] > 0 and p["at_bound"] is False
    assert [s["id"] for s in doc["stations"]] == ["S1", "S2"]
    for s in doc["stations"]:
        assert {"id", "translation", "rotation", "std"} <= set(s)
        assert _vector(s["translation"], 3) and _vector(s["rotation"], 3) and _vector(s["std"], 6)
        assert np.linalg.norm(s["rotation"]) < 180.0  # a rotation vector in deg
    assert [t["point"] for t in doc["tool_points"]] == [1, 2, 3]
    for t in doc["tool_points"]:
        assert {"point", "estimate", "std"} <= set(t)
        assert _vector(t["estimate"], 3) and _vector(t["std"], 3)
    assert _number(doc["sigma"]) and 0.005 < doc["sigma"] < 0.02  # mm; simulated with 0.01 mm
    assert _number(doc["chi2_dof"]) and doc["chi2_dof"] > 0
    for key in ("before", "after"):
        check_residual_block(doc["residuals"][key])
    assert "validation" not in doc["residuals"]
    assert isinstance(doc["iterations"], int) and not isinstance(doc["iterations"], bool)
    assert doc["iterations"] >= 1 and doc["converged"] is True


def test_truth_json_has_the_result_layout_with_the_true_values(files):
    truth = json.loads((files / "truth.json").read_text())
    result = json.loads((files / "result.json").read_text())
    assert truth["schema_version"] == 1 and truth["robot"] == result["robot"]
    assert [p["name"] for p in truth["parameters"]] == KR270_PARAMETERS
    for p in truth["parameters"]:
        assert PARAMETER_FIELDS <= set(p)
        assert p["deviation"] == pytest.approx(p["estimate"] - p["nominal"], abs=1e-12)
    assert [s["id"] for s in truth["stations"]] == ["S1", "S2"]
    for s in truth["stations"]:
        assert _vector(s["translation"], 3) and _vector(s["rotation"], 3) and _vector(s["std"], 6)
    for t in truth["tool_points"]:
        assert _vector(t["estimate"], 3) and _vector(t["std"], 3)
    assert truth["sigma"] == 0.01
    # truth.json is usable wherever result.json is: compensate with the true robot.
    assert truth["covariance"]["names"] == result["covariance"]["names"]


def test_at_bound_parameter_sits_on_its_bound_with_zero_std(files, tmp_path, capsys):
    truth = json.loads((files / "truth.json").read_text())
    dev = {p["name"]: p["deviation"] for p in truth["parameters"]}
    name = max(("px1", "px2", "px3"), key=lambda n: abs(dev[n]))
    assert abs(dev[name]) > 0.05
    lo, hi = (0.0, 0.02) if dev[name] > 0 else (-0.02, 0.0)  # deviation bounds, the truth outside
    (tmp_path / "b.toml").write_text(f"{name} = [{lo}, {hi}]\n")
    status, _, err = run_cli(identify_main, [files / "meas.csv", "-o", tmp_path / "r.json", "--bounds",
                                             tmp_path / "b.toml"], capsys)
    assert status == 0, err
    doc = json.loads((tmp_path / "r.json").read_text())
    p = next(p for p in doc["parameters"] if p["name"] == name)
    assert p["at_bound"] is True
    assert p["deviation"] == pytest.approx(hi if dev[name] > 0 else lo, abs=1e-9)
    assert p["estimate"] == pytest.approx(p["nominal"] + p["deviation"], abs=1e-9)
    assert p["std"] == 0.0  # treated as fixed in the covariance
    assert all(q["at_bound"] is False for q in doc["parameters"] if q["name"] != name)


def test_evaluate_json_fields_and_rho0_by_spec_formula(files, kr270_doc, tmp_path, capsys):
    status, out, err = run_cli(doe_main, ["evaluate", files / "plan.csv", "--trials", "12", "--report",
                                          tmp_path / "e.json", "--sigma", "0.02"], capsys)
    assert status == 0, err
    doc = json.loads((tmp_path / "e.json").read_text())
    assert doc["schema_version"] == 1
    assert _number(doc["rho0"]) and _number(doc["mc_rho0"]) and _vector(doc["mc_ci95"], 2)
    assert doc["trials"] == 12 and isinstance(doc["trials"], int)
    assert doc["mc_ci95"][0] < doc["mc_rho0"] < doc["mc_ci95"][1]
    q, repeats = read_plan_csv(files / "plan.csv", 6)
    expected = independent_rho0(kr270_doc, np.repeat(q, repeats, axis=0), np.array([kr270_doc["test_pose"]]),
                                0.02)
    assert doc["rho0"] == pytest.approx(expected, rel=1e-6)
    assert 0.3 < doc["mc_rho0"] / doc["rho0"] < 2.0  # 12 trials: a loose sanity band


def test_evaluate_without_trials_reports_the_prediction_only(files, kr270_doc, tmp_path, capsys):
    q0 = "--test-pose=" + ",".join(str(v) for v in kr270_doc["test_pose"])
    q1 = "--test-pose=10,-60,80,20,40,10"
    status, _, err = run_cli(doe_main, ["evaluate", files / "plan.csv", q0, q1, "--known", "tool",
                                        "--fix", "pz5", "--report", tmp_path / "e.json"], capsys)
    assert status == 0, err
    doc = json.loads((tmp_path / "e.json").read_text())
    assert doc["schema_version"] == 1 and doc.get("trials", 0) == 0 and "mc_rho0" not in doc
    q, repeats = read_plan_csv(files / "plan.csv", 6)
    expected = independent_rho0(kr270_doc, np.repeat(q, repeats, axis=0),
                                np.array([kr270_doc["test_pose"], [10, -60, 80, 20, 40, 10]]), 0.01,
                                known=("tool",), fix=("pz5",))
    assert doc["rho0"] == pytest.approx(expected, rel=1e-6)


def test_reported_tcp_moves_rigidly_with_the_estimated_points(files):
    """SPEC, The TCP: nominal tcp in F carried by the least-squares rigid motion of the points."""
    for name in ("result.json", "truth.json"):
        doc = json.loads((files / name).read_text())
        _, _, points = document_model(doc)
        _, tcp = tool_in_flange(doc["robot"], points)
        np.testing.assert_allclose(doc["tcp"], tcp, atol=1e-9)
        assert np.linalg.norm(tcp - np.array(doc["robot"]["tcp"])) > 0.1  # the points did move
