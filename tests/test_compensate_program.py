"""Compensation of robot programs (issue 10): Cartesian targets in the controllers' orientation
conventions, tool and user frames, ``--output joints|cartesian``, ``dq_max``, ``status``, ``--keep-going``.

Checked against the mathematics: the conventions against scipy's Rotation; the TRUE robot (of a
simulation) driven by the output reaching the targets, its tool frame computed here from the true
deviations and tool points; the nominal controller emulated by nominal inverse kinematics.
"""

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import identify
import model
from doe.plan import Plan
from doe.simulate import simulate
from identify.__main__ import main as identify_main
from identify.compensate import CalibratedModel
from model.inverse_kinematics import ToolFrame, solve_pose, tool_pose
from model.orientation import (CONVENTIONS, ORIENTATION_COLUMNS, frame_from_xyz_rotvec, orientation_from_rotation,
                               rotation_from_orientation)

PLAN = Plan(np.array([[38, -144, 110, 79, -35, -9], [-70, -3, 4, -160, 64, -69],
                      [-36, -11, -95, -8, 95, 16], [-53, -57, 106, -93, 123, 110],
                      [-167, -81, 19, -66, 122, 58], [137, -127, 33, -8, 57, -37]], float),
            np.array([3, 3, 3, 3, 3, 3]))
TOOL_FRAME = "310.5,-12.0,85.25,12.0,-30.0,95.0"       # mm, rotation vector deg
USER_FRAME = "1500.0,-250.0,400.0,3.0,-2.0,60.0"


# --- conventions ---------------------------------------------------------------------------------

def _scipy_matrix(values, convention):
    if convention == "abc":      # KUKA: R = Rz(a) Ry(b) Rx(c), intrinsic z-y'-x''
        return Rotation.from_euler("ZYX", values, degrees=True).as_matrix()
    if convention == "wpr":      # FANUC: R = Rz(r) Ry(p) Rx(w)
        return Rotation.from_euler("ZYX", values[:, ::-1], degrees=True).as_matrix()
    if convention == "quat":     # ABB: scalar first; scipy is scalar last
        return Rotation.from_quat(values[:, [1, 2, 3, 0]]).as_matrix()
    return Rotation.from_rotvec(values, degrees=True).as_matrix()


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_each_convention_is_scipys_rotation_to_1e_12(convention):
    rng = np.random.default_rng(3)
    R = Rotation.random(400, random_state=7).as_matrix()
    # Gimbal lock (b = +-90 deg), half turns and identity: angles are not unique there, matrices are.
    special = Rotation.from_euler("ZYX", [[30, 90, 20], [-50, -90, 10], [0, 0, 180], [180, 0, 0], [0, 0, 0],
                                          [90, 89.9999999, -90]], degrees=True).as_matrix()
    R = np.concatenate([R, special])
    values = orientation_from_rotation(R, convention)
    assert values.shape == (len(R), len(ORIENTATION_COLUMNS[convention]))
    assert np.max(np.abs(_scipy_matrix(values, convention) - R)) < 1e-12      # written out = scipy's reading
    assert np.max(np.abs(rotation_from_orientation(values, convention) - R)) < 1e-12
    # Reading arbitrary values, as a controller's file has them.
    if convention == "quat":
        raw = rng.normal(size=(400, 4))
        raw /= np.linalg.norm(raw, axis=1, keepdims=True)
    elif convention == "rotvec":
        raw = rng.uniform(-100, 100, size=(400, 3))
    else:
        raw = rng.uniform(-180, 180, size=(400, 3))
    assert np.max(np.abs(rotation_from_orientation(raw, convention) - _scipy_matrix(raw, convention))) < 1e-12


def test_frames_x_y_z_rotvec():
    R, t = frame_from_xyz_rotvec([1.0, 2.0, 3.0, 0.0, 0.0, 90.0])
    np.testing.assert_allclose(R @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-15)
    np.testing.assert_array_equal(t, [1.0, 2.0, 3.0])


# --- simulated calibration -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


@pytest.fixture(scope="module")
def exact(tmp_path_factory, kr270):
    """A perturbed kr270 identified from 18 noise-free measurements (sigma 0)."""
    d = tmp_path_factory.mktemp("program")
    measurements, truth = simulate(kr270, PLAN, rng=np.random.default_rng(21), sigma=0.0)
    result = identify.identify(kr270, measurements)
    (d / "result.json").write_text(json.dumps(identify.result_document(result, kr270)))
    return d, truth


def _program(robot, n, seed):
    """Joint configurations inside the limits, away from the wrist singularity (|q5| > 10 deg)."""
    rng = np.random.default_rng(seed)
    lim = robot.joint_limits
    q = rng.uniform(lim[:, 0] + 10, lim[:, 1] - 10, size=(n, robot.n_joints))
    q[:, 4] = np.sign(q[:, 4]) * np.maximum(np.abs(q[:, 4]), 10.0)
    return q


def _write_cartesian(path, R, p, convention, q=None):
    cols = ["x", "y", "z", *ORIENTATION_COLUMNS[convention]]
    values = np.concatenate([p, orientation_from_rotation(R, convention)], axis=1)
    lines = [",".join(["id"] + cols + ([f"q{k}" for k in range(1, 7)] if q is not None else []))]
    for k, v in enumerate(values):
        lines.append(",".join([f"T{k}"] + [repr(float(x)) for x in v]
                              + ([repr(float(x)) for x in q[k]] if q is not None else [])))
    path.write_text("\n".join(lines) + "\n")


def _read(path):
    return list(csv.DictReader(path.open()))


def _joints(rows):
    return np.array([[float(r[f"q{k}"]) for k in range(1, 7)] for r in rows])


def _pose_columns(rows, convention):
    p = np.array([[float(r[c]) for c in "xyz"] for r in rows])
    o = np.array([[float(r[c]) for c in ORIENTATION_COLUMNS[convention]] for r in rows])
    return rotation_from_orientation(o, convention), p


def _frame(text):
    return frame_from_xyz_rotvec([float(v) for v in text.split(",")])


def _true_tool(kr270, truth, production):
    """The true robot and its tool frame: the measurement tool's frame carried with the TRUE points,
    or the production frame in the true F."""
    true = CalibratedModel(kr270, truth.deviations, truth.tool_points)
    return true.identified_robot(), true.tool_frames(production)[1]


def _angle_deg(Ra, Rb):
    cos = np.clip((np.trace(Ra @ np.swapaxes(Rb, 1, 2), axis1=1, axis2=2) - 1) / 2, -1, 1)
    # arccos loses precision near 0: use the norm of the antisymmetric part there.
    A = Ra @ np.swapaxes(Rb, 1, 2)
    s = np.linalg.norm(np.stack([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0], A[:, 1, 0] - A[:, 0, 1]], 1),
                       axis=1) / 2
    return np.degrees(np.arctan2(s, cos))


CASES = [  # (convention, flags): the measurement tool in the base frame; production tools; a user frame
    ("abc", []),
    ("quat", ["--tool-frame", TOOL_FRAME, "--user-frame", USER_FRAME]),
    ("wpr", ["--tcp", "250,30,-40"]),
    ("rotvec", ["--user-frame", USER_FRAME]),
]


@pytest.mark.parametrize("convention, flags", CASES, ids=[c[0] for c in CASES])
def test_true_robot_reaches_cartesian_targets_with_joints_and_with_cartesian_output(exact, kr270, convention,
                                                                                     flags):
    d, truth = exact
    production = None
    if "--tool-frame" in flags:
        production = ToolFrame(*_frame(TOOL_FRAME))
    elif "--tcp" in flags:
        production = ToolFrame.at([250.0, 30.0, -40.0])
    nominal_tool = production or ToolFrame.at(kr270.tcp)
    q_program = _program(kr270, 12, seed=len(flags) + 5)
    R_base, p_base = tool_pose(kr270, nominal_tool, q_program)       # where the nominal program goes
    R_user, t_user = _frame(USER_FRAME) if "--user-frame" in flags else (np.eye(3), np.zeros(3))
    targets = d / f"targets_{convention}.csv"
    _write_cartesian(targets, R_user.T @ R_base, (p_base - t_user) @ R_user, convention)
    true_robot, true_tool = _true_tool(kr270, truth, production)

    out = d / f"joints_{convention}.csv"
    assert identify_main(["compensate", str(targets), "--result", str(d / "result.json"), "-o", str(out)]
                         + flags) == 0
    rows = _read(out)
    assert list(rows[0])[-3:] == ["error", "dq_max", "status"]
    assert all(r["status"] == "ok" for r in rows)
    q = _joints(rows)
    R_true, p_true = tool_pose(true_robot, true_tool, q)
    assert np.max(np.linalg.norm(p_true - p_base, axis=1)) < 1e-6              # mm
    assert np.max(_angle_deg(R_true, R_base)) < 1e-6                           # deg
    # Uncompensated, the true robot misses: the correction is real.
    R_miss, p_miss = tool_pose(true_robot, true_tool, q_program)
    assert np.min(np.linalg.norm(p_miss - p_base, axis=1)) > 0.05

    # --output cartesian: poses for the unmodified controller, which solves them with the nominal model
    # on the program's branch (a controller's status/turn or confdata): the joint columns give it.
    hinted = d / f"hinted_{convention}.csv"
    _write_cartesian(hinted, R_user.T @ R_base, (p_base - t_user) @ R_user, convention, q=q_program)
    out_c = d / f"cartesian_{convention}.csv"
    assert identify_main(["compensate", str(hinted), "--result", str(d / "result.json"), "-o", str(out_c),
                          "--output", "cartesian"] + flags) == 0
    rows_c = _read(out_c)
    assert list(rows_c[0]) == ["id", "x", "y", "z", *ORIENTATION_COLUMNS[convention],
                               *[f"q{k}" for k in range(1, 7)], "error", "dq_max", "status"]
    R_cmd, p_cmd = _pose_columns(rows_c, convention)
    R_cmd, p_cmd = R_user @ R_cmd, t_user + p_cmd @ R_user.T
    # The controller: nominal IK started from the program's own joints.
    controller = solve_pose(kr270, nominal_tool, R_cmd, p_cmd, q_program)
    assert np.all(controller.converged)
    np.testing.assert_allclose(controller.q, _joints(rows_c), atol=1e-6)   # the joints written out
    R_true, p_true = tool_pose(true_robot, true_tool, controller.q)
    assert np.max(np.linalg.norm(p_true - p_base, axis=1)) < 1e-6
    assert np.max(_angle_deg(R_true, R_base)) < 1e-6
    # dq_max: the largest joint change against the nominal solution (the program's joints here).
    np.testing.assert_allclose([float(r["dq_max"]) for r in rows_c],
                               np.max(np.abs(_joints(rows_c) - q_program), axis=1), atol=1e-6)
