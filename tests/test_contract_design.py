"""Contract audit of ``python -m doe design``: user errors, design.json fields, the plan written.

rho0 of the plan written is recomputed from plan.csv by SPEC's formula with finite differences of
the chain (test_contract_support.independent_rho0); planar2r against the closed form of eq. 41.
"""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from test_contract_errors import check_user_error
from test_contract_support import flange_transform, independent_rho0, listing, read_plan_csv, run_cli

ROBOTS = Path(model.__file__).parent / "robots"
PROG = "python -m doe design"
DESIGN_FIELDS = {"schema_version", "rho0", "bound", "efficiency", "measurements", "poses", "sigma",
                 "criterion", "candidates", "time_s", "random_rho0", "d_optimal_rho0"}


def _doc(name):
    return tomllib.loads((ROBOTS / f"{name}.toml").read_text())


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("design_inputs")
    (d / "cand_header.csv").write_text("x\n1,2\n")
    (d / "cand_nan.csv").write_text("q1,q2,q3,q4,q5,q6\n0,-10,nan,0,0,0\n")
    (d / "cand_joints.csv").write_text("q1,q2\n0,0\n")
    (d / "cand_limits.csv").write_text("q1,q2,q3,q4,q5,q6\n0,10,0,0,0,0\n")
    (d / "adir").mkdir()
    return d


ERRORS = [
    ("--robot nosuch", ["nosuch"]),
    ("--test-pose=1,2", ["--test-pose", "6"]),
    ("--test-pose=a,b,c,d,e,f", ["--test-pose"]),
    ("--test-pose=nan,-10,0,0,0,0", ["--test-pose"]),
    ("--measurements 0", ["--measurements"]),
    ("--measurements=-3", ["--measurements"]),
    ("--measurements 3", ["--measurements", "5"]),  # 33 unknowns need >= 5 poses (issue 4)
    ("--poses 3", ["--poses", "5"]),
    ("--poses 0", ["--poses"]),
    ("--poses 30", ["--poses"]),
    ("--sigma=-1", ["--sigma"]),
    ("--sigma 0", ["--sigma"]),
    ("--sigma nan", ["--sigma"]),
    ("--candidates 0", ["--candidates"]),
    ("--candidates-file {in}/missing.csv", ["missing.csv"]),
    ("--candidates-file {in}/cand_header.csv", ["cand_header.csv:1", "q1"]),
    ("--candidates-file {in}/cand_nan.csv", ["cand_nan.csv:2"]),
    ("--candidates-file {in}/cand_joints.csv", ["cand_joints.csv:1", "q3"]),
    ("--candidates-file {in}/cand_limits.csv", ["cand_limits.csv:2", "q2"]),
    ("--known foo", ["--known"]),
    ("--fix zz1", ["zz1"]),
    ("--fix " + ",".join("px1 py1 phix1 dq2 px2 phix2 phiz2 dq3 px3 pz3 phiz3 dq4 py4 pz4 phiz4 dq5 pz5 "
                         "phiz5".split()), ["fixed"]),
    ("--robot planar2r --known none", ["planar2r", "px2"]),
    ("--target-rho0=-1", ["--target-rho0"]),
    ("--target-rho0 0", ["--target-rho0"]),
]


@pytest.mark.parametrize("flags,names", ERRORS, ids=[f for f, _ in ERRORS])
def test_design_user_mistake_is_one_line_exit_2_and_writes_nothing(flags, names, inputs, tmp_path, capsys):
    argv = ["design"] + flags.format(**{"in": inputs}).split() + ["-o", str(tmp_path / "plan.csv"),
                                                                   "--report", str(tmp_path / "design.json")]
    check_user_error(doe_main, PROG, argv, names, capsys, tmp_path, inputs)


@pytest.mark.parametrize("outputs,names", [
    ("-o {out}/nodir/p.csv --report {out}/d.json", ["nodir"]),
    ("-o {out}/p.csv --report {out}/nodir/d.json", ["nodir"]),
    ("-o {in}/adir --report {out}/d.json", ["adir"]),
    ("-o {out}/p.csv --report {in}/adir", ["adir"]),
])
def test_design_bad_output_path_is_one_line_exit_2_and_writes_nothing(outputs, names, inputs, tmp_path, capsys):
    argv = ["design", "--robot", "planar2r", "--measurements", "2"]
    argv += outputs.format(**{"in": inputs, "out": tmp_path}).split()
    check_user_error(doe_main, PROG, argv, names, capsys, tmp_path, inputs)


def test_design_too_few_candidates_is_a_user_error(inputs, tmp_path, capsys):
    check_user_error(doe_main, PROG, ["design", "--candidates", "3", "-o", str(tmp_path / "p.csv"),
                                      "--report", str(tmp_path / "d.json")], ["--candidates"], capsys, tmp_path)


def test_design_test_pose_outside_limits_is_a_user_error(inputs, tmp_path, capsys):
    check_user_error(doe_main, PROG, ["design", "--robot", "planar2r", "--test-pose=0,200", "--measurements", "2",
                                      "-o", str(tmp_path / "p.csv"), "--report", str(tmp_path / "d.json")],
                     ["test pose", "q2"], capsys, tmp_path)


@pytest.mark.parametrize("argv", [
    "design --robot planar2r --measurements 2 --seed=-1 -o {out}/p.csv --report {out}/d.json",
    "simulate {plan} -o {out}/m.csv --robot planar2r --seed=-1",
])
def test_negative_seed_is_a_user_error(argv, tmp_path, tmp_path_factory, capsys):
    plan = tmp_path_factory.mktemp("seed_plan") / "plan.csv"
    plan.write_text("pose,q1,q2,repeats\n1,0,45,1\n2,30,-45,1\n")
    check_user_error(doe_main, "python -m doe", argv.format(out=tmp_path, plan=plan).split(), ["--seed"], capsys,
                     tmp_path)


# --- design.json and the plan written ---------------------------------------------------------------

@pytest.fixture(scope="module")
def kr270_design(tmp_path_factory):
    d = tmp_path_factory.mktemp("kr270_design")
    status = doe_main(["design", "--candidates", "100", "-o", str(d / "plan.csv"), "--report",
                       str(d / "design.json")])
    assert status == 0
    return d, json.loads((d / "design.json").read_text())


def check_design_json(doc):
    # SPEC's keys, and of the v2 additions only the feasibility record and, when the design printed
    # any note: lines, those notes (reports only gain keys).
    assert set(doc) - {"notes"} == DESIGN_FIELDS | {"feasibility"}
    assert all(isinstance(n, str) and n for n in doc.get("notes", [])), doc.get("notes")
    assert doc["feasibility"]["joint_margin"] == 2.0
    assert doc["schema_version"] == 1
    for key in ("rho0", "bound", "efficiency", "sigma", "time_s", "random_rho0", "d_optimal_rho0"):
        assert isinstance(doc[key], float) and np.isfinite(doc[key]) and doc[key] > 0, key
    for key in ("measurements", "poses", "candidates"):
        assert isinstance(doc[key], int) and not isinstance(doc[key], bool) and doc[key] > 0, key
    assert 0 < doc["efficiency"] <= 1
    assert isinstance(doc["criterion"], str)


def test_kr270_design_json_and_plan_follow_spec(kr270_design):
    d, doc = kr270_design
    check_design_json(doc)
    assert (doc["measurements"], doc["sigma"], doc["criterion"], doc["candidates"]) == (18, 0.01, "test-pose", 100)
    robot = _doc("kr270")
    q, repeats = read_plan_csv(d / "plan.csv", 6)
    assert repeats.sum() == doc["measurements"] and len(q) == doc["poses"] and np.all(repeats >= 1)
    limits = np.array([e["limits"] for e in sorted((e for e in robot["chain"] if "joint" in e),
                                                   key=lambda e: e["joint"])])
    assert np.all((q >= limits[:, 0] - 1e-9) & (q <= limits[:, 1] + 1e-9))
    lo, hi = np.array(robot["workcell"]["min"]), np.array(robot["workcell"]["max"])
    points = np.array(robot["tool_points"])
    for qi in q:
        T = flange_transform(robot, qi)
        p = T[:3, 3] + points @ T[:3, :3].T
        assert np.all((p >= lo - 1e-6) & (p <= hi + 1e-6)), qi
    # rho0 is that of the plan written (SPEC's formula, base and tool unknown), and it beats the others.
    rho0 = independent_rho0(robot, np.repeat(q, repeats, axis=0), np.array([robot["test_pose"]]), 0.01)
    assert doc["rho0"] == pytest.approx(rho0, rel=1e-5)
    assert doc["rho0"] < doc["d_optimal_rho0"] and doc["rho0"] < doc["random_rho0"]


def test_planar2r_design_reaches_eq41_with_repeats_differing_by_at_most_one(tmp_path, capsys):
    status, _, err = run_cli(doe_main, ["design", "--robot", "planar2r", "--measurements", "5", "--poses", "2",
                                        "--sigma", "1", "--candidates", "200", "-o", tmp_path / "p.csv",
                                        "--report", tmp_path / "d.json"], capsys)
    assert status == 0, err
    doc = json.loads((tmp_path / "d.json").read_text())
    check_design_json(doc)
    assert (doc["measurements"], doc["poses"], doc["sigma"]) == (5, 2, 1.0)
    q, repeats = read_plan_csv(tmp_path / "p.csv", 2)
    assert sorted(repeats) == [2, 3]
    robot = _doc("planar2r")
    rho0 = independent_rho0(robot, np.repeat(q, repeats, axis=0), np.array([robot["test_pose"]]), 1.0,
                            known=("base", "tool"))
    assert doc["rho0"] == pytest.approx(rho0, rel=1e-6)
    # eq. 41: the optimum at q20 = 20 deg is sqrt((1 + sin q20) / 2) per unit sigma, for any N (per N / 2).
    optimum = np.sqrt((1 + np.sin(np.radians(20.0))) / 2) * np.sqrt(2 / 5)
    assert doc["rho0"] == pytest.approx(optimum, rel=2e-3)
    assert doc["bound"] <= doc["rho0"] * (1 + 1e-6)
    assert listing(tmp_path) == ["d.json", "p.csv"]
