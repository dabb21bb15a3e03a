"""Generation of complete and irreducible parameter sets (paper, Section 3).

The reference is the mathematics, not the code: SPEC's 18 KR-270 parameters
(eq. 5-7), Zhuang's count 4R + 2P + 6 of independent parameters (base and
tool included, so 4R + 2P - 6 principal ones), and the rank of the stacked
measurement Jacobian computed afresh for every generated robot.
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest

import model
from model.__main__ import main
from model.errors import RobotFileError
from model.identifiability import check_identifiability, random_configurations
from model.reduction import build_complete_model, load_structure, reduce_structure
from model.unknowns import Unknowns

DATA = Path(__file__).parent / "data"
SPEC_18 = tuple("px1 py1 phix1 dq2 px2 phix2 phiz2 dq3 px3 pz3 phiz3 "
                "dq4 py4 pz4 phiz4 dq5 pz5 phiz5".split())
STRUCTURES = {  # name: (revolute, prismatic) joints
    "kr270": (6, 0), "ur": (6, 0), "skew": (6, 0), "stanford": (5, 1), "gantry": (3, 3),
}


@pytest.fixture(scope="module")
def reductions():
    return {name: reduce_structure(load_structure(DATA / f"{name}_structure.toml"))
            for name in STRUCTURES}


def test_kr270_structure_gives_specs_18_with_nominal_values(reductions):
    generated = reductions["kr270"].robot
    builtin = model.load_robot("kr270")
    assert generated.parameter_names == SPEC_18
    assert generated.parameter_units == builtin.parameter_units
    np.testing.assert_array_equal(generated.nominal, builtin.nominal)
    assert generated.nominal[:10].tolist() == [350, 0, 0, 0, 1150, 0, 0, 0, 1200, 41]


def test_kr270_structure_has_the_kinematics_of_the_builtin(reductions):
    generated = reductions["kr270"].robot
    builtin = model.load_robot("kr270")
    rng = np.random.default_rng(11)
    q = random_configurations(builtin, 200, rng)
    deviations = dict(zip(SPEC_18, rng.normal(size=18)))
    for dev in (None, deviations):
        np.testing.assert_allclose(generated.positions(q, dev), builtin.positions(q, dev), rtol=0, atol=1e-9)
        np.testing.assert_allclose(generated.parameter_jacobian(q, dev), builtin.parameter_jacobian(q, dev),
                                   rtol=0, atol=1e-9)


def test_kr270_minimal_structure_gives_the_same_model(tmp_path):
    """Without the zero placeholders (Ty 0, Rx 0 ...) the same 18 parameters land in the same places."""
    text = (DATA / "kr270_structure.toml").read_text()
    document = tomllib.loads(text)
    minimal = [e for e in document["chain"] if "joint" in e or e["value"] != 0.0]
    assert len(minimal) == 11
    lines = [line for line in text.splitlines() if not ("value = 0.0" in line and "joint" not in line)]
    path = tmp_path / "kr270_minimal.toml"
    path.write_text("\n".join(lines) + "\n")
    generated = reduce_structure(load_structure(path)).robot
    builtin = model.load_robot("kr270")
    assert generated.parameter_names == SPEC_18
    np.testing.assert_array_equal(generated.nominal, builtin.nominal)
    q = random_configurations(builtin, 100, np.random.default_rng(3))
    dev = dict(zip(SPEC_18, np.random.default_rng(4).normal(size=18)))
    np.testing.assert_allclose(generated.positions(q, dev), builtin.positions(q, dev), rtol=0, atol=1e-9)


def test_kr270_eliminations_are_the_papers(reductions):
    r = reductions["kr270"]
    eliminated = {c.name for c, _ in r.eliminated}
    assert len(r.complete.candidates) == 42
    # Section 3: {Ry L1, Tz L2, Rx L3, Ry L4, Tx L5, Rx L5}, dq1, dq6 (Remark 2), link 6 (Remark 3).
    assert {"phiy1", "pz2", "phix3", "phiy4", "px5", "phix5", "dq1", "dq6",
            "py6", "pz6", "phiy6", "phiz6"} <= eliminated
    assert {c.name for c, _ in r.eliminated if c.group in ("base", "tool")} == {
        f"{p}{s}" for p in ("px", "py", "pz", "phix", "phiy", "phiz") for s in ("0", "tool")}
    equivalent = dict((c.name, dict(combo)) for c, combo in r.eliminated)
    # pz2 (parallel axes 2, 3 a distance px2 = 1150 mm apart) acts like -dq2 + dq3 by 1/1150 rad per mm.
    k = 180.0 / np.pi / 1150.0
    assert set(equivalent["pz2"]) == {"dq2", "dq3"}
    assert equivalent["pz2"]["dq2"] == pytest.approx(-k, rel=1e-6)
    assert equivalent["pz2"]["dq3"] == pytest.approx(k, rel=1e-6)
    assert equivalent["phiy1"] == pytest.approx({"dq2": 1.0})
    assert equivalent["dq1"] == pytest.approx({"S1.rz": 1.0})


def test_eliminating_px2_instead_of_pz2_leaves_kr270_rank_deficient(reductions):
    """The issue's clarification: for parallel axes drop the translation perpendicular to the common normal."""
    complete = reductions["kr270"].complete.robot
    kept = set(SPEC_18) - {"px2"} | {"pz2"}
    fix = [n for n in complete.parameter_names if n not in kept]
    report = check_identifiability(complete, known=(), fix=fix)
    assert report.rank == report.names.__len__() - 1
    assert {"pz2", "dq2", "dq3"} <= {n for n, _ in report.dependent[0]}


@pytest.mark.parametrize("name", sorted(STRUCTURES))
def test_generated_set_is_complete_and_irreducible(reductions, name):
    """Full column rank with station and tool columns; any eliminated parameter put back breaks it."""
    r = reductions[name]
    n_revolute, n_prismatic = STRUCTURES[name]
    robot = r.robot
    # Zhuang: 4R + 2P + 6 independent parameters, base (6) and tool (6) included.
    assert len(robot.parameter_names) == 4 * n_revolute + 2 * n_prismatic + 6 - 12
    assert robot.joint_types.count("prismatic") == n_prismatic
    check = check_identifiability(robot, known=(), n_configs=40, seed=5)
    assert check.full_rank, check.summary()
    assert check.rank == len(robot.parameter_names) + 6 + 3 * robot.n_points
    complete = r.complete.robot
    principal = set(robot.parameter_names)
    for c, _ in r.eliminated:
        fix = [n for n in complete.parameter_names if n not in principal and n != c.name]
        back = check_identifiability(complete, known=(), fix=fix, n_configs=40, seed=5)
        assert back.rank == len(back.names) - 1, f"{name}: {c.name} put back: {back.summary()}"
        assert c.name in {n for n, _ in back.dependent[0]}
    assert r.verified


def test_literal_rules_with_the_clarifications_agree_with_the_numerical_reduction(reductions):
    """KR-270 and UR: the Section 3 rules read from the nominal axes give exactly the greedy eliminations."""
    for name in ("kr270", "ur"):
        assert reductions[name].rule_mismatch == ([], []), name
    for name, r in reductions.items():
        unruled, overruled = r.rule_mismatch
        assert overruled == [], f"{name}: a rule eliminates identifiable {overruled}"
    # Rules do not cover a rotation about a prismatic axis, nor skew axes: the greedy does.
    assert reductions["stanford"].rule_mismatch[0] == ["phix2"]
    assert set(reductions["skew"].rule_mismatch[0]) == {"phix3", "phiy4"}


def test_ur_parallel_axes_drop_the_translation_perpendicular_to_the_common_normal(reductions):
    r = reductions["ur"]
    kept = set(r.kept)
    # Joints 2, 3, 4 turn about y and their common normals run along x: pz2 and pz3 go, px2 and px3 stay.
    assert {"px2", "px3", "dq2", "dq3", "dq4"} <= kept
    assert not {"pz2", "pz3"} & kept
    equivalent = dict((c.name, dict(combo)) for c, combo in r.eliminated)
    assert set(equivalent["pz2"]) == {"dq2", "dq3"}
    assert set(equivalent["pz3"]) == {"dq3", "dq4"}
    # Fixed nominal offsets along joint axes stay fixed transforms with their values.
    fixed = [(e.transform, e.value) for e in r.robot.chain if e.param is None and e.joint is None]
    assert ("Ty", -119.7) in fixed and ("Ty", 93.0) in fixed and ("Tz", 89.2) in fixed


def test_prismatic_joint_offset_kept_and_link_translation_along_it_eliminated(reductions):
    r = reductions["stanford"]
    assert "dq3" in r.kept                      # offset of the prismatic boom, mm
    assert r.robot.parameter_units[r.robot.parameter_index("dq3")] == "mm"
    assert "px2" not in r.kept                  # translation along the boom axis: same as dq3
    equivalent = dict((c.name, dict(combo)) for c, combo in r.eliminated)
    assert equivalent["px2"] == pytest.approx({"dq3": 1.0})
    gantry = reductions["gantry"]
    # Offsets of the first prismatic axes are translations of the base: they merge into the station.
    assert not {"dq1", "dq2", "dq3"} & set(gantry.kept)


def test_generated_robot_file_round_trip(reductions, tmp_path):
    for name, r in reductions.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(model.dump_robot_toml(r.robot))
        loaded = model.load_robot(path)
        assert loaded.parameter_names == r.robot.parameter_names
        q = random_configurations(loaded, 20, np.random.default_rng(1))
        np.testing.assert_allclose(loaded.positions(q), r.robot.positions(q), rtol=0, atol=1e-9)


def test_complete_model_counts():
    complete = build_complete_model(load_structure(DATA / "stanford_structure.toml"))
    groups = [c.group for c in complete.candidates]
    # base 6 + 6 offsets + 5 revolute links x 4 + 1 prismatic link x 2 + tool 6
    assert (groups.count("base"), groups.count("joint"), groups.count("link"), groups.count("tool")) == (6, 6, 22, 6)
    # Completeness: the complete model spans everything the generated one does, and no more.
    unknowns = Unknowns.build(complete.robot, known=())
    check = check_identifiability(complete.robot, unknowns=unknowns, n_configs=40)
    assert check.rank == 16 + 6 + 9


def test_structure_with_param_keys_is_refused():
    with pytest.raises(RobotFileError, match=r"kr270 \(built-in\): chain\[2\]\.param: .*no param keys"):
        load_structure("kr270")


def test_reduce_command_writes_the_robot_file(tmp_path, capsys):
    out = tmp_path / "robot.toml"
    assert main(["reduce", str(DATA / "kr270_structure.toml"), "-o", str(out)]) == 0
    printed = capsys.readouterr()
    assert "kept 18 principal parameters: " + " ".join(SPEC_18) in printed.out
    assert "put-back check: each of the 24 eliminated parameters, added back, adds no rank" in printed.out
    robot = model.load_robot(out)
    assert robot.parameter_names == SPEC_18
    assert main(["reduce", str(DATA / "ur_structure.toml")]) == 0
    printed = capsys.readouterr()
    assert tomllib.loads(printed.out)["name"] == "ur-type"
    assert "kept 18 principal parameters" in printed.err


def test_reduce_command_error_is_one_line_and_writes_nothing(tmp_path, capsys):
    structure = tmp_path / "with_param.toml"
    structure.write_text((DATA / "kr270_structure.toml").read_text().replace(
        '{ T = "Tx", value = 350.0 }', '{ T = "Tx", value = 350.0, param = "a1" }'))
    out = tmp_path / "robot.toml"
    assert main(["reduce", str(structure), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(structure) in err and "chain[2].param" in err
    assert "Traceback" not in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [structure]


def test_station_and_tool_that_cannot_be_told_apart_are_reported(tmp_path):
    """planar2r's structure: a planar arm with one point cannot separate station z from tool z."""
    text = model.dump_robot_toml(model.load_robot("planar2r")).replace(', param = "px1"', "")
    path = tmp_path / "planar.toml"
    path.write_text(text.replace(', param = "px2"', ""))
    r = reduce_structure(load_structure(path))
    assert [name for name, _ in r.nuisance_dependent] == ["t1.z"]
    assert dict(r.nuisance_dependent[0][1]) == pytest.approx({"S1.tz": 1.0})
    assert not r.verified and not r.check.full_rank and not r.put_back_failures
    assert "cannot be told apart: t1.z = +1*S1.tz" in r.report()
    # With base and tool known (as planar2r's file says) the generated set is identifiable.
    assert check_identifiability(r.robot).full_rank
