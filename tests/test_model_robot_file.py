"""Robot files: ``model show``, the TOML round trip, and one-line errors for bad files."""

import json
from importlib import resources

import numpy as np
import pytest

import model
from model.__main__ import main
from model.chain import ChainElement
from model.identifiability import random_configurations

SPEC_18 = ("px1 py1 phix1 dq2 px2 phix2 phiz2 dq3 px3 pz3 phiz3 "
           "dq4 py4 pz4 phiz4 dq5 pz5 phiz5").split()
KR270_TEXT = resources.files("model.robots").joinpath("kr270.toml").read_text()


def test_show_kr270_json_lists_specs_18_in_order_with_nominal_values(capsys):
    assert main(["show", "kr270", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    params = info["parameters"]
    assert [p["name"] for p in params] == SPEC_18
    assert [p["nominal"] for p in params] == [350, 0, 0, 0, 1150, 0, 0, 0, 1200, 41, 0, 0, 0, 0, 0, 0, 0, 0]
    units = {p["name"]: p["unit"] for p in params}
    assert units["px1"] == "mm" and units["dq2"] == "deg" and units["phiz5"] == "deg"
    assert [j["limits"] for j in info["joints"]][1] == [-145.0, 0.0]
    check = info["identifiability"]
    assert check["full_rank"] and check["unknowns"] == 18 + 6 + 9 and check["rank"] == 33


def test_show_text_default_robot_and_planar2r(capsys):
    assert main(["show"]) == 0
    out = capsys.readouterr().out
    assert "robot kr270" in out and "phiz5" in out and "identifiable: 33 unknowns" in out
    assert main(["show", "planar2r"]) == 0
    out = capsys.readouterr().out
    assert "identifiable: 2 unknowns" in out and "known groups: base, tool" in out


def _kinematics_equal(a, b, seed=0):
    q = random_configurations(a, 50, np.random.default_rng(seed))
    dev = np.random.default_rng(seed + 1).normal(size=len(a.parameter_names))
    np.testing.assert_allclose(b.positions(q, dev), a.positions(q, dev), rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.parameter_jacobian(q, dev), a.parameter_jacobian(q, dev), rtol=0, atol=1e-9)


def _unusual_robot():
    """Bounds, a direction -1 joint, a joint with a home offset, a prismatic joint and a fixed rotation."""
    chain = (
        ChainElement("Tz", 400.0),
        ChainElement("Rz", 90.0, joint=1, direction=-1.0, limits=(-170.0, 170.0)),
        ChainElement("Tx", 250.0, param="px1", bounds=(-2.0, 2.0)),
        ChainElement("Rx", -90.0),
        ChainElement("Tz", 0.0, joint=2, limits=(100.0, 800.0), param="dq2"),
        ChainElement("Rz", 0.0, param="phiz2", bounds=(-0.5, 0.25)),
        ChainElement("Ry", 0.0, joint=3, limits=(-120.0, 120.0)),
        ChainElement("Tx", 120.5),
    )
    base = model.load_robot("kr270")
    return base.replace(name="unusual", description="round-trip test \"quoted\"", chain=chain,
                        test_pose=np.array([10.0, 300.0, -20.0]), known=("tool",))


@pytest.mark.parametrize("make", [lambda: model.load_robot("kr270"), lambda: model.load_robot("planar2r"),
                                  _unusual_robot], ids=["kr270", "planar2r", "unusual"])
def test_robot_file_round_trip(make, tmp_path):
    robot = make()
    path = tmp_path / "robot.toml"
    path.write_text(model.dump_robot_toml(robot))
    loaded = model.load_robot(path)
    assert model.robot_to_dict(loaded) == model.robot_to_dict(robot)
    assert loaded.parameter_names == robot.parameter_names
    assert loaded.parameter_bounds == robot.parameter_bounds
    assert loaded.joint_types == robot.joint_types
    _kinematics_equal(robot, loaded)


def test_builtin_files_read_to_their_own_documents():
    """What load + robot_to_dict gives back is exactly the shipped TOML document."""
    import tomllib

    for name in model.BUILT_IN_ROBOTS:
        text = resources.files("model.robots").joinpath(f"{name}.toml").read_text()
        assert model.robot_to_dict(model.load_robot(name)) == tomllib.loads(text)


BAD_FILES = {
    "unknown transform": ('{ T = "Tx", value = 350.0, param = "px1" }',
                          '{ T = "Tw", value = 350.0, param = "px1" }', "chain[2].T"),
    "missing value": ('{ T = "Tz", value = 675.0 }', '{ T = "Tz" }', "chain[0].value"),
    "duplicate parameter": ('param = "py1"', 'param = "px1"', "chain[3].param"),
    "joint index gap": ("joint = 6,", "joint = 7,", "chain"),
    "limits reversed": ("limits = [-145.0, 0.0]", "limits = [0.0, -145.0]", "chain[5].limits"),
    "unknown key": ("known = []", "known = []\ncolour = \"orange\"", "colour"),
    "unknown element key": ('{ T = "Tz", value = 675.0 }', '{ T = "Tz", value = 675.0, parm = "a" }',
                            "chain[0].parm"),
    "bad schema_version": ("schema_version = 1", "schema_version = 2", "schema_version"),
    "wrong tool point": ("[278.44, 103.73, -2.17]", "[278.44, 103.73]", "tool_points[2]"),
    "not toml": ("known = []", "known = [", "toml"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_robot_file_is_one_line_naming_file_and_key(case, tmp_path, capsys):
    old, new, key = BAD_FILES[case]
    assert old in KR270_TEXT
    path = tmp_path / "bad.toml"
    path.write_text(KR270_TEXT.replace(old, new, 1))
    assert main(["show", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert f"{path}: {key}" in lines[0]
    assert "Traceback" not in captured.err


@pytest.mark.parametrize("name", ["kr271", "no/such/robot.toml"])
def test_unknown_robot_is_exit_2(name, capsys):
    assert main(["show", name]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and name in lines[0] and "kr270" in lines[0]
    assert captured.out == ""
