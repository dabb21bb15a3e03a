"""``python -m model import``: URDF and DH tables as complete and irreducible robot files.

The references are independent of the importer: yourdfpy's own forward
kinematics of the URDF, 4x4 products of the URDF origins and Rodrigues
rotations written here, and the textbook DH products (standard
Rz Tz Tx Rx, Craig's Rx Tx Rz Tz). Tolerance 1e-9 mm on positions (the chain
differs from a 4x4 product only by rounding).
"""

import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import model
from model.__main__ import main
from model.errors import RobotFileError
from model.identifiability import check_identifiability, random_configurations
from model.import_command import import_robot
from model.reduction import reduce_structure
from model.robot_file import dump_robot_toml, robot_from_dict
from model.unknowns import Unknowns

EXAMPLES = resources.files("model.examples")
URDF = Path(str(EXAMPLES.joinpath("ur5.urdf")))
DH = Path(str(EXAMPLES.joinpath("ur5_dh.csv")))
TOOL = Path(str(EXAMPLES.joinpath("ur5_tool.toml")))


def _rot(axis, angle_rad):
    """Rodrigues rotation about a unit axis, as a 4x4."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K
    return T


def _trans(v):
    T = np.eye(4)
    T[:3, 3] = v
    return T


def _origin(xyz_m, rpy_rad):
    r, p, y = rpy_rad
    return _trans(np.asarray(xyz_m) * 1000.0) @ _rot([0, 0, 1], y) @ _rot([0, 1, 0], p) @ _rot([1, 0, 0], r)


def _flange(robot, q):
    R, o = robot.flange_pose(q)
    T = np.tile(np.eye(4), (len(q), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, o
    return T


@pytest.fixture(scope="module")
def ur5_urdf():
    return import_robot(URDF, TOOL)


def test_imported_urdf_has_yourdfpys_forward_kinematics(ur5_urdf):
    import yourdfpy

    robot = ur5_urdf.robot
    reference = yourdfpy.URDF.load(str(URDF), build_scene_graph=True, load_meshes=False)
    q = random_configurations(robot, 100, np.random.default_rng(1))
    expected = []
    for qk in q:
        reference.update_cfg(np.radians(qk))
        T = reference.get_transform("tool0", "base_link")
        expected.append(np.block([[T[:3, :3], T[:3, 3:] * 1000.0], [0, 0, 0, 1]]))
    np.testing.assert_allclose(_flange(robot, q), np.array(expected), rtol=0, atol=1e-9)


def test_imported_urdf_reduces_to_33_unknowns_like_model_reduce_on_a_handwritten_file(ur5_urdf, tmp_path):
    robot = ur5_urdf.robot
    assert len(robot.parameter_names) == 18 and robot.reduced_for_points == 3
    report = check_identifiability(robot, known=())
    assert report.full_rank and Unknowns.build(robot, known=()).size == 33
    assert ur5_urdf.verified
    # The same arm written by hand as a joint structure (DH frames, z joint axes).
    handwritten = tmp_path / "ur5_structure.toml"
    handwritten.write_text(TOOL.read_text() + """
schema_version = 1
name = "ur5-by-hand"
chain = [
  { T = "Rz", joint = 1, limits = [-180.0, 180.0] },
  { T = "Tz", value = 89.159 }, { T = "Rx", value = 90.0 },
  { T = "Rz", joint = 2, limits = [-180.0, 0.0] },
  { T = "Tx", value = -425.0 },
  { T = "Rz", joint = 3, limits = [-160.0, 160.0] },
  { T = "Tx", value = -392.25 },
  { T = "Rz", joint = 4, limits = [-180.0, 180.0] },
  { T = "Tz", value = 109.15 }, { T = "Rx", value = 90.0 },
  { T = "Rz", joint = 5, limits = [-180.0, 180.0] },
  { T = "Tz", value = 94.65 }, { T = "Rx", value = -90.0 },
  { T = "Rz", joint = 6, limits = [-180.0, 180.0] },
  { T = "Tz", value = 82.3 },
]
""")
    out = tmp_path / "by_hand.toml"
    assert main(["reduce", str(handwritten), "-o", str(out)]) == 0
    by_hand = model.load_robot(out)
    assert by_hand.parameter_names == robot.parameter_names
    np.testing.assert_array_equal(by_hand.nominal, robot.nominal)
    rng = np.random.default_rng(2)
    q = random_configurations(robot, 50, rng)
    deviations = rng.normal(size=18)
    np.testing.assert_allclose(robot.positions(q, deviations), by_hand.positions(q, deviations), atol=1e-9)


def test_each_parameter_names_the_urdf_joint_whose_origin_it_changes(ur5_urdf):
    chain = {e.param: e for e in ur5_urdf.robot.chain if e.param}
    assert chain["dq2"].source == "shoulder_lift_joint"
    assert chain["px2"].source == "elbow_joint" and chain["px2"].value == -425.0   # a2 = -425 mm
    assert chain["px3"].source == "wrist_1_joint" and chain["px3"].value == -392.25


def _tilted_urdf(tmp_path):
    """Tilted revolute axes, a negative axis, a prismatic joint, a continuous joint, fixed joints between."""
    text = """<?xml version="1.0"?>
<robot name="odd">
  <link name="world"/><link name="base"/><link name="l1"/><link name="l2"/><link name="l2b"/>
  <link name="l3"/><link name="l4"/><link name="tip"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.1 0.2 0.3"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0.5"/><axis xyz="0.3 -0.2 0.9327379053"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.1 0" rpy="-0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="between" type="fixed"><parent link="l2"/><child link="l2b"/>
    <origin xyz="0 0.02 0.03" rpy="0.3 -0.2 0.1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2b"/><child link="l3"/>
    <origin xyz="0.3 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j4" type="continuous"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.25 0.01"/><axis xyz="0.6 0.8 0"/></joint>
  <joint name="tipj" type="fixed"><parent link="l4"/><child link="tip"/><origin xyz="0 0 0.1"/></joint>
</robot>
"""
    path = tmp_path / "odd.urdf"
    path.write_text(text)
    axes = {"j1": np.array([0.3, -0.2, 0.9327379053]), "j2": [0, 1, 0], "j3": [-1, 0, 0], "j4": [0.6, 0.8, 0]}
    origins = {"mount": _origin([0.1, -0.2, 0.3], [0.1, 0.2, 0.3]), "j1": _origin([0, 0, 0.4], [0, 0, 0.5]),
               "j2": _origin([0.05, 0.1, 0], [-0.4, 0, 0]), "between": _origin([0, 0.02, 0.03], [0.3, -0.2, 0.1]),
               "j3": _origin([0.3, 0, 0], [math.pi / 2, 0, 0]), "j4": _origin([0, 0.25, 0.01], [0, 0, 0]),
               "tipj": _origin([0, 0, 0.1], [0, 0, 0])}

    def fk(q_deg_mm):
        T = origins["mount"] @ origins["j1"] @ _rot(axes["j1"], math.radians(q_deg_mm[0]))
        a2 = np.asarray(axes["j2"], float)
        T = T @ origins["j2"] @ _trans(a2 * q_deg_mm[1])
        T = T @ origins["between"] @ origins["j3"] @ _rot(axes["j3"], math.radians(q_deg_mm[2]))
        T = T @ origins["j4"] @ _rot(axes["j4"], math.radians(q_deg_mm[3]))
        return T @ origins["tipj"]

    return path, fk


def test_tilted_axes_prismatic_continuous_and_fixed_joints_match_a_4x4_product(tmp_path):
    path, fk = _tilted_urdf(tmp_path)
    tool = tmp_path / "tool.toml"
    tool.write_text("tool_points = [[10.0, 0.0, 0.0], [0.0, 20.0, 0.0], [0.0, 0.0, 30.0]]\n")
    reduction = import_robot(path, tool)
    robot = reduction.robot
    assert robot.joint_types == ("revolute", "prismatic", "revolute", "revolute")
    np.testing.assert_allclose(robot.joint_limits, [[-2 * 180 / math.pi, 2 * 180 / math.pi], [-300, 500],
                                                    [-180 / math.pi, 180 / math.pi], [-180, 180]], atol=1e-12)
    q = random_configurations(robot, 100, np.random.default_rng(3))
    expected = np.array([fk(qk) for qk in q])
    np.testing.assert_allclose(_flange(robot, q), expected, rtol=0, atol=1e-9)
    assert reduction.check.full_rank
    # Zhuang: 4R + 2P + 6 independent parameters, less 12 for station and 3 tool points.
    assert len(robot.parameter_names) == 4 * 3 + 2 * 1 + 6 - 12


def _textbook_dh(rows, q, convention):
    T = np.eye(4)
    for (kind, a, alpha, d, theta, direction), qk in zip(rows, q):
        theta_k = theta + (direction * qk if kind == "R" else 0.0)
        d_k = d + (direction * qk if kind == "P" else 0.0)
        Rz, Tz = _rot([0, 0, 1], math.radians(theta_k)), _trans([0, 0, d_k])
        Tx, Rx = _trans([a, 0, 0]), _rot([1, 0, 0], math.radians(alpha))
        T = T @ (Rz @ Tz @ Tx @ Rx if convention == "standard" else Rx @ Tx @ Rz @ Tz)
    return T


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dh_table_matches_the_textbook_product(tmp_path, convention):
    rows = [("R", 0.0, 90.0, 400.0, 10.0, 1), ("R", 500.0, -30.0, 20.0, -90.0, -1),
            ("P", 40.0, 90.0, 100.0, 15.0, 1), ("R", 0.0, -90.0, 300.0, 0.0, 1),
            ("R", 25.0, 45.0, 0.0, 5.0, -1), ("R", 0.0, 0.0, 80.0, 0.0, 1)]
    lines = ["# a test arm", "joint,type,a,alpha,d,theta,lo,hi,direction"]
    for k, (kind, a, alpha, d, theta, s) in enumerate(rows, start=1):
        lo, hi = (-100, 200) if kind == "P" else (-170, 170)
        lines.append(f"j{k},{kind},{a},{alpha},{d},{theta},{lo},{hi},{s}")
    table = tmp_path / "arm.csv"
    table.write_text("\n".join(lines) + "\n")
    reduction = import_robot(table, TOOL, convention=convention)
    robot = reduction.robot
    q = random_configurations(robot, 100, np.random.default_rng(4))
    expected = np.array([_textbook_dh(rows, qk, convention) for qk in q])
    np.testing.assert_allclose(_flange(robot, q), expected, rtol=0, atol=1e-9)
    assert reduction.check.full_rank and len(robot.parameter_names) == 4 * 5 + 2 - 6


def test_example_dh_table_is_the_example_urdf(ur5_urdf):
    dh = import_robot(DH, TOOL).robot
    urdf = ur5_urdf.robot
    assert dh.parameter_names == urdf.parameter_names
    q = random_configurations(urdf, 100, np.random.default_rng(5))
    np.testing.assert_allclose(_flange(dh, q), _flange(urdf, q), rtol=0, atol=1e-9)


def test_robot_file_round_trip_keeps_sources_and_refuses_another_number_of_points(ur5_urdf, tmp_path):
    robot = ur5_urdf.robot
    path = tmp_path / "ur5.toml"
    path.write_text(dump_robot_toml(robot))
    loaded = model.load_robot(path)
    assert [e.source for e in loaded.chain] == [e.source for e in robot.chain]
    assert loaded.imported == robot.imported and loaded.reduced_for_points == 3
    document = model.robot_to_dict(loaded)
    document["tool_points"] = document["tool_points"][:1]
    document.pop("tcp")
    with pytest.raises(RobotFileError, match="reduced for 3"):
        robot_from_dict(document, source="x.toml")


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


MINI = """<?xml version="1.0"?>
<robot name="mini">
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""

BAD_INPUTS = {
    "malformed XML": ("bad.urdf", MINI.replace("</robot>", ""), [], "line"),
    "missing link": ("bad.urdf", MINI.replace('<child link="c"/>', '<child link="nowhere"/>'), [],
                     "joint 'j2' <child link='nowhere'>"),
    "NaN in origin": ("bad.urdf", MINI.replace('xyz="0.2 0 0"', 'xyz="nan 0 0"'), [], "joint 'j2' <origin xyz>"),
    "flange not below base": ("bad.urdf", MINI, ["--base", "c", "--flange", "b"], "not below the base"),
    "unknown flange": ("bad.urdf", MINI, ["--flange", "zz"], "--flange zz"),
    "mimic joint": ("bad.urdf", MINI.replace('<origin xyz="0.2 0 0"/>', '<origin xyz="0.2 0 0"/><mimic joint="j1"/>'),
                    [], "joint 'j2' <mimic joint='j1'>"),
    "closed chain": ("bad.urdf", MINI.replace("</robot>", '<joint name="j3" type="fixed"><parent link="a"/>'
                                                          '<child link="c"/></joint></robot>'), [], "closed chain"),
    "two leaves": ("bad.urdf", MINI.replace("</robot>", '<link name="d"/><joint name="j3" type="fixed">'
                                                        '<parent link="b"/><child link="d"/></joint></robot>'),
                   [], "2 leaf links below 'a' (c, d)"),
    "unknown DH type": ("bad.csv", "joint,type,a,alpha,d,theta\n1,R,0,90,100,0\n2,X,100,0,0,0\n", [],
                        "bad.csv:3: column type"),
    "NaN in DH": ("bad.csv", "joint,type,a,alpha,d,theta\n1,R,0,90,nan,0\n", [], "bad.csv:2: column d"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_one_line_naming_file_and_element_and_writes_nothing(tmp_path, capsys, case):
    name, text, extra, expected = BAD_INPUTS[case]
    source = _write(tmp_path, name, text)
    out = tmp_path / "robot.toml"
    status = main(["import", str(source), "--tool", str(TOOL), "-o", str(out)] + extra)
    err = capsys.readouterr().err
    assert status == 2 and not out.exists()
    assert err.count("\n") == 1 and str(source) in err and expected in err, err


def test_tool_file_is_required(tmp_path, capsys):
    assert main(["import", str(URDF), "-o", str(tmp_path / "r.toml")]) == 2
    assert "--tool TOOL.toml is required" in capsys.readouterr().err


def test_import_command_writes_the_robot_and_reports_sources(tmp_path, capsys):
    out = tmp_path / "ur5.toml"
    assert main(["import", str(DH), "--tool", str(TOOL), "-o", str(out)]) == 0
    report = capsys.readouterr().out
    assert "33 unknowns, full column rank" in report
    assert "px2     Tx nominal -425 mm: DH row 'shoulder_lift'" in report
    robot = model.load_robot(out)
    assert robot.imported["format"] == "dh" and robot.n_joints == 6


def test_cli_modules_do_not_import_yourdfpy_until_a_urdf_is_read():
    """yourdfpy pulls in trimesh (~2 s): the command-line front ends must import it lazily."""
    import subprocess
    import sys

    code = ("import sys, model.__main__, identify.__main__, model.import_command, model.urdf_import, "
            "model.dh_import, identify.export_command, identify.export; "
            "sys.exit(int(any(m in sys.modules for m in ('yourdfpy', 'trimesh'))))")
    assert subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent.parent).returncode == 0
