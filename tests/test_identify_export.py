"""``python -m identify export``: the calibrated robot as a robot TOML file and as the source URDF.

References: yourdfpy reading the written URDF (its own forward kinematics), and
the identified robot of result.json (nominal + deviations, estimated tool
points). The URDF text outside the rewritten ``<origin>`` attributes must be
the source's byte for byte.
"""

import json
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from identify.compensate import model_from_result
from model.__main__ import main as model_main
from model.identifiability import random_configurations

EXAMPLES = resources.files("model.examples")
URDF = Path(str(EXAMPLES.joinpath("ur5.urdf")))
DH = Path(str(EXAMPLES.joinpath("ur5_dh.csv")))
TOOL = Path(str(EXAMPLES.joinpath("ur5_tool.toml")))


def _run(main, argv):
    status = main([str(a) for a in argv])
    assert status == 0, f"{argv} -> {status}"


def _plan(path, robot, n, seed):
    q = random_configurations(robot, n, np.random.default_rng(seed))
    lines = ["pose," + ",".join(f"q{k + 1}" for k in range(robot.n_joints)) + ",repeats"]
    lines += [f"{i + 1}," + ",".join(f"{v:.6f}" for v in qk) + ",1" for i, qk in enumerate(q)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """UR-type arm imported from the example URDF, simulated with deviations of 0.5 mm / 0.1 deg
    (bounded px2 to check the shift), identified, exported to URDF and TOML."""
    d = tmp_path_factory.mktemp("export")
    _run(model_main, ["import", URDF, "--tool", TOOL, "-o", d / "ur5.toml"])
    text = (d / "ur5.toml").read_text().replace('param = "px2",', 'param = "px2", bounds = [-5.0, 5.0],')
    (d / "ur5.toml").write_text(text)
    robot = model.load_robot(d / "ur5.toml")
    _run(doe_main, ["simulate", _plan(d / "plan.csv", robot, 30, 1), "--robot", d / "ur5.toml",
                    "-o", d / "meas.csv", "--truth", d / "truth.json", "--deviation-std", "0.5,0.1",
                    "--sigma", "0.001", "--seed", "2"])
    _run(identify_main, [d / "meas.csv", "--robot", d / "ur5.toml", "-o", d / "result.json"])
    _run(identify_main, ["export", d / "result.json", "--format", "urdf", "-o", d / "calibrated.urdf",
                         "--tracker-to-base", d / "station.toml"])
    _run(identify_main, ["export", d / "result.json", "--format", "toml", "-o", d / "calibrated.toml"])
    document = json.loads((d / "result.json").read_text())
    return d, model_from_result(document, "result.json"), document


def test_exported_urdf_read_by_yourdfpy_has_the_identified_flange(calibrated):
    import yourdfpy

    d, result, _ = calibrated
    identified = result.identified_robot()
    assert np.max(np.abs(result.deviations)) > 0.05            # a real calibration, not the nominal robot
    urdf = yourdfpy.URDF.load(str(d / "calibrated.urdf"), build_scene_graph=True, load_meshes=False)
    q = random_configurations(identified, 100, np.random.default_rng(7))
    R, o = identified.flange_pose(q)
    names = urdf.actuated_joint_names
    worst = 0.0
    for qk, Rk, ok in zip(q, R, o):
        urdf.update_cfg(dict(zip(names, np.radians(qk))))
        T = urdf.get_transform("tool0", "base_link")
        worst = max(worst, np.linalg.norm(T[:3, 3] * 1000.0 - ok), 1000.0 * np.max(np.abs(T[:3, :3] - Rk)))
    assert worst < 1e-6, worst
    # ... while the source URDF's flange misses it by the calibration itself.
    source = yourdfpy.URDF.load(str(URDF), build_scene_graph=True, load_meshes=False)
    source.update_cfg(dict(zip(names, np.radians(q[0]))))
    assert np.linalg.norm(source.get_transform("tool0", "base_link")[:3, 3] * 1000.0 - o[0]) > 0.1


def test_exported_urdf_keeps_every_byte_outside_the_origins(calibrated):
    d, _, _ = calibrated
    source, written = URDF.read_bytes(), (d / "calibrated.urdf").read_bytes()
    assert source != written
    origin = re.compile(rb"<origin [^>]*/>")
    assert origin.sub(b"", source) == origin.sub(b"", written)
    assert len(origin.findall(source)) == len(origin.findall(written))
    # Joint offsets are folded into the origins: no <calibration> tags.
    assert b"<calibration" not in written


def test_station_file_holds_the_identified_station_both_ways(calibrated):
    d, _, document = calibrated
    station = tomllib.loads((d / "station.toml").read_text())["station"][0]
    expected = document["stations"][0]
    assert station["id"] == expected["id"]
    np.testing.assert_allclose(station["base_to_tracker"]["translation"], expected["translation"], atol=1e-9)
    t, r = np.array(expected["translation"]), np.radians(expected["rotation"])
    R = model.rotations.rotation_from_vector(r)
    np.testing.assert_allclose(station["tracker_to_base"]["translation"], -R.T @ t, atol=1e-9)


def test_exported_toml_loads_as_the_identified_robot(calibrated):
    d, result, _ = calibrated
    identified = result.identified_robot()
    loaded = model.load_robot(d / "calibrated.toml")
    assert loaded.name == "ur5_example_calibrated"
    assert loaded.parameter_names == identified.parameter_names
    np.testing.assert_array_equal(loaded.tool_points, result.tool_points)
    np.testing.assert_allclose(loaded.tcp, result.tcp, atol=1e-12)
    q = random_configurations(identified, 100, np.random.default_rng(8))
    np.testing.assert_allclose(loaded.positions(q), identified.positions(q), rtol=0, atol=1e-9)
    R1, o1 = loaded.flange_pose(q)
    R2, o2 = identified.flange_pose(q)
    np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-9)
    # Bounds shifted: the same absolute interval of px2.
    dev = result.deviations[result.nominal.parameter_index("px2")]
    lo, hi = loaded.parameter_bounds["px2"]
    assert lo == pytest.approx(-5.0 - dev, abs=1e-12) and hi == pytest.approx(5.0 - dev, abs=1e-12)
    assert loaded.imported == result.nominal.imported                # it can be exported to URDF again


def test_urdf_export_refuses_nongeometric_terms_and_robots_not_from_a_urdf(calibrated, tmp_path, capsys):
    d, _, document = calibrated
    nongeo = dict(document, robot=dict(document["robot"], nongeometric={"gravity": [2, 3]}))
    (tmp_path / "nongeo.json").write_text(json.dumps(nongeo))
    out = tmp_path / "x.urdf"
    assert identify_main(["export", str(tmp_path / "nongeo.json"), "--format", "urdf", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "non-geometric" in err and err.count("\n") == 1 and not out.exists()
    handwritten = dict(document, robot={k: v for k, v in document["robot"].items() if k != "imported"})
    (tmp_path / "hand.json").write_text(json.dumps(handwritten))
    assert identify_main(["export", str(tmp_path / "hand.json"), "--format", "urdf", "-o", str(out)]) == 2
    assert "give --urdf SOURCE.urdf" in capsys.readouterr().err and not out.exists()
    # Another URDF (other joints) is refused, not silently mis-edited.
    other = tmp_path / "other.urdf"
    other.write_text(URDF.read_text().replace("elbow_joint", "knee_joint"))
    assert identify_main(["export", str(d / "result.json"), "--format", "urdf", "--urdf", str(other),
                          "-o", str(out)]) == 2
    assert "not the robot's" in capsys.readouterr().err and not out.exists()
    assert identify_main(["export", str(d / "result.json"), "--format", "urdf", "--urdf", str(other),
                          "-o", str(other)]) == 2
    assert "is the source URDF being read" in capsys.readouterr().err


def test_whole_loop_on_an_imported_dh_robot_from_the_command_line(tmp_path):
    """import -> design -> simulate -> identify -> compensate -> export, every step a command."""
    d = tmp_path
    _run(model_main, ["import", DH, "--tool", TOOL, "-o", d / "ur5.toml"])
    _run(doe_main, ["design", "--robot", d / "ur5.toml", "--candidates", "60", "--measurements", "20",
                    "--poses", "10", "-o", d / "plan.csv", "--report", d / "design.json"])
    _run(doe_main, ["simulate", d / "plan.csv", "--robot", d / "ur5.toml", "-o", d / "meas.csv",
                    "--truth", d / "truth.json", "--seed", "4"])
    _run(identify_main, [d / "meas.csv", "--robot", d / "ur5.toml", "-o", d / "result.json"])
    (d / "targets.csv").write_text("q1,q2,q3,q4,q5,q6\n10,-60,80,-110,-80,30\n-40,-120,60,-30,70,100\n")
    _run(identify_main, ["compensate", d / "targets.csv", "--result", d / "result.json", "-o", d / "out.csv"])
    _run(identify_main, ["export", d / "result.json", "--format", "toml", "-o", d / "calibrated.toml"])
    truth = model_from_result(json.loads((d / "truth.json").read_text()), "truth.json").identified_robot()
    nominal = model.load_robot(d / "ur5.toml")
    rows = (d / "out.csv").read_text().splitlines()[1:]
    q = np.array([[float(v) for v in r.split(",")[:6]] for r in rows])
    targets = np.array([[10, -60, 80, -110, -80, 30], [-40, -120, 60, -30, 70, 100]], float)
    tcp_true = truth.positions(q, points=truth.tcp[None, :])[:, 0]
    tcp_nominal = nominal.positions(targets, points=nominal.tcp[None, :])[:, 0]
    # sigma 0.01 mm, 20 measurements: rho0 is a few um, so 0.1 mm is a margin of >20 sigma of the
    # remaining error (deterministic seeds anyway). Uncompensated, or compensated with a wrong model,
    # the TCP misses by the simulated deviations (0.5 mm, 0.05 deg over ~1 m: about 1 mm).
    assert np.max(np.linalg.norm(tcp_true - tcp_nominal, axis=1)) < 0.1
    assert model.load_robot(d / "calibrated.toml").name == "ur5_dh_calibrated"


ODD = """<?xml version="1.0"?>
<robot name="odd">
  <!-- tilted and negative axes, a prismatic joint, a joint without <origin>, fixed joints between -->
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l2b"/><link name="l3"/><link name="l4"/>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0.5"/><axis xyz="0.3 -0.2 0.9327379053"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0.1 0" rpy="-0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="between" type="fixed"><parent link="l2"/><child link="l2b"/>
    <origin xyz="0 0.02 0.03" rpy="0.3 -0.2 0.1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2b"/><child link="l3"/>
    <axis xyz="-1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j4" type="continuous"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.25 0.01"/><axis xyz="0.6 0.8 0"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="tip"/>
    <origin xyz="0.1 0 0.1" rpy="0 1.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""


def test_urdf_export_with_tilted_prismatic_and_missing_origins_follows_the_identified_robot(tmp_path):
    """Library level (no identification): random deviations of every parameter and random tool points."""
    import yourdfpy

    from identify.compensate import CalibratedModel
    from identify.export import calibrated_urdf
    from model.import_command import import_robot

    source = tmp_path / "odd.urdf"
    source.write_text(ODD)
    tool = tmp_path / "tool.toml"
    tool.write_text("tool_points = [[10.0, 0.0, 0.0], [0.0, 20.0, 0.0], [0.0, 0.0, 30.0]]\n")
    robot = import_robot(source, tool).robot
    rng = np.random.default_rng(9)
    deviations = rng.normal(scale=0.5, size=len(robot.parameter_names))
    calibrated = CalibratedModel(robot, deviations, robot.tool_points + rng.normal(size=(3, 3)))
    export = calibrated_urdf(calibrated, source)
    assert "j3" in export.changed and export.flange_error < 1e-6
    written = tmp_path / "written.urdf"
    written.write_bytes(export.text)
    urdf = yourdfpy.URDF.load(str(written), build_scene_graph=True, load_meshes=False)
    identified = calibrated.identified_robot()
    q = random_configurations(identified, 100, np.random.default_rng(10))
    R, o = identified.flange_pose(q)
    worst = 0.0
    for qk, Rk, ok in zip(q, R, o):
        cfg = dict(zip(urdf.actuated_joint_names, [np.radians(qk[0]), qk[1] / 1000.0, *np.radians(qk[2:])]))
        urdf.update_cfg(cfg)
        T = urdf.get_transform("tip", "base")
        worst = max(worst, np.linalg.norm(T[:3, 3] * 1000.0 - ok), 1000.0 * np.max(np.abs(T[:3, :3] - Rk)))
    assert worst < 1e-6, worst
    assert b"<!-- tilted and negative axes" in export.text


def test_toml_export_shifts_bounds_of_chain_and_nongeometric_parameters():
    from identify.compensate import CalibratedModel
    from identify.export import calibrated_robot
    from model.import_command import import_robot

    document = model.robot_to_dict(import_robot(DH, TOOL).robot)
    document["chain"][1]["bounds"] = [-2.0, 3.0]
    name = document["chain"][1]["param"]
    document["nongeometric"] = {"gravity": [2], "bounds": {"c2": [-1.0, 1.0]}}
    robot = model.robot_from_dict(document)
    deviations = np.zeros(len(robot.parameter_names))
    deviations[robot.parameter_index(name)] = 0.5
    deviations[robot.parameter_index("c2")] = -0.25
    out = calibrated_robot(CalibratedModel(robot, deviations, robot.tool_points))
    assert out.parameter_bounds[name] == pytest.approx((-2.5, 2.5))
    assert out.nongeometric.bounds["c2"] == pytest.approx((-0.75, 1.25))
    assert out.nominal[robot.parameter_index("c2")] == pytest.approx(-0.25)
