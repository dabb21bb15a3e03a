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
    """Joint configurations inside the limits, away from the wrist (|q5| > 10 deg) and elbow (|q3 - 2| > 10
    deg: stretched, where a nominal target may lie beyond the real robot's reach) singularities."""
    rng = np.random.default_rng(seed)
    lim = robot.joint_limits
    q = rng.uniform(lim[:, 0] + 10, lim[:, 1] - 10, size=(n, robot.n_joints))
    q[:, 4] = np.sign(q[:, 4]) * np.maximum(np.abs(q[:, 4]), 10.0)
    elbow = np.abs(q[:, 2] - 2.0) < 10.0
    q[elbow, 2] = 2.0 + np.where(q[elbow, 2] >= 2.0, 10.0, -10.0)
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


# --- programs: row status, --keep-going, bad input -------------------------------------------------

def _path(robot, n):
    """A smooth program of n joint configurations (the wrist kept away from q5 = 0)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    mid = np.array([0.0, -70.0, 60.0, 0.0, 60.0, 0.0])
    amplitude = np.array([120.0, 40.0, 50.0, 120.0, 40.0, 150.0])
    return mid + amplitude * np.sin(2 * np.pi * (t * np.array([1.0, 2.0, 1.5, 3.0, 2.5, 1.7]) + 0.1))


def test_a_2000_row_program_with_2_unreachable_rows(exact, kr270, capsys):
    d, truth = exact
    q = _path(kr270, 2000)
    R, p = tool_pose(kr270, ToolFrame.at(kr270.tcp), q)
    p[[700, 1500]] = [[9000.0, 0.0, 500.0], [0.0, -7000.0, 3000.0]]      # far beyond the arm's 3.3 m reach
    targets = d / "program.csv"
    _write_cartesian(targets, R, p, "abc")
    out = d / "program_out.csv"
    argv = ["compensate", str(targets), "--result", str(d / "result.json"), "-o", str(out)]
    assert identify_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{targets}:702: out of reach" in err[0], err       # line 702: header + row 701
    assert not out.exists()
    assert identify_main(argv + ["--keep-going"]) == 0
    err = capsys.readouterr().err
    assert "2 of 2000 target(s) could not be corrected" in err
    rows = _read(out)
    assert len(rows) == 2000 and [r["id"] for r in rows] == [f"T{k}" for k in range(2000)]
    bad = [k for k, r in enumerate(rows) if r["status"] != "ok"]
    assert bad == [700, 1500]
    assert all(rows[k]["status"].startswith("out of reach") and rows[k]["q1"] == "" for k in bad)
    good = np.array([k for k in range(2000) if k not in bad])
    true_robot, true_tool = _true_tool(kr270, truth, None)
    R_true, p_true = tool_pose(true_robot, true_tool, _joints([rows[k] for k in good]))
    assert np.max(np.linalg.norm(p_true - p[good], axis=1)) < 1e-6
    assert np.max(_angle_deg(R_true, R[good])) < 1e-6
    # Continuity: no row jumps to another branch (the program moves < 1 deg per row).
    assert np.max(np.abs(np.diff(_joints([rows[k] for k in good]), axis=0))) < 3.0


def test_joint_changes_above_1_deg_are_warned_naming_the_row(exact, kr270, capsys):
    d, _ = exact
    # At q5 = 1 deg the wrist is close to singular: a full-pose correction turns q4 and q6 by degrees.
    q = np.array([[10.0, -80.0, 70.0, 20.0, 1.0, 30.0], [10.0, -80.0, 70.0, 20.0, 60.0, 30.0]])
    targets = d / "wrist.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n" + "".join(",".join(map(str, r)) + "\n" for r in q))
    out = d / "wrist_out.csv"
    assert identify_main(["compensate", str(targets), "--result", str(d / "result.json"), "-o", str(out)]) == 0
    warning = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    rows = _read(out)
    dq = [float(r["dq_max"]) for r in rows]
    assert dq[0] > 1.0 > dq[1]
    assert len(warning) == 1 and f"{targets}: 1 target(s)" in warning[0] and "line 2 (" in warning[0]


BAD = [  # (header, row, flags, message, row-level: --keep-going marks it)
    ("x,y,z,a,b", "1000,0,2000,0,90", [], "found only a,b (abc)", False),
    ("x,y,z,u,v,w2", "1000,0,2000,0,90,0", [], "x,y,z without orientation columns", False),
    ("x,y,z,a,b,c", "1000,0,2000,0,90,0", ["--orientation", "wpr"], "--orientation wpr: header lacks column(s) w,p,r",
     False),
    ("x,y,z,a,b,c,w,p,r", "1000,0,2000,0,90,0,0,90,0", [], "several orientation conventions", False),
    ("x,y,z,qw,qx,qy,qz", "1500,0,2000,0,0,0,0", [], "quaternion of zero norm", True),
    ("x,y,z,qw,qx,qy,qz", "1500,0,2000,0.5,0,0,0", [], "quaternion norm 0.5 is not 1", True),
    ("x,y,z,a,b,c", "1500,0,2000,1.2,0.3,-3.1", [], "look like radians", True),
    ("x,y,z,a,b,c", "1500,0,nan,0,90,0", [], "must be finite", True),
    ("x,y,z,a,b,c", "1500,0,2000,zero,90,0", [], "column a: 'zero' is not a number", True),
]


@pytest.mark.parametrize("header, row, flags, message, row_level", BAD, ids=[b[3][:24] for b in BAD])
def test_bad_cartesian_input_is_one_line_naming_the_row_or_marked_with_keep_going(exact, kr270, capsys, header,
                                                                                    row, flags, message, row_level):
    d, _ = exact
    R, p = tool_pose(kr270, ToolFrame.at(kr270.tcp), np.array([[10.0, -80.0, 70.0, 20.0, 60.0, 30.0]]))
    convention = next((c for c, cols in ORIENTATION_COLUMNS.items() if ",".join(cols) in header), "abc")
    n = len(header.split(","))
    good = ",".join(repr(float(v)) for v in [*p[0], *orientation_from_rotation(R, convention)[0]][:n])
    if "radians" in message:
        good = "1500,0,2000,0.1,0.2,0.3"        # a whole program in radians
    targets = d / f"bad{abs(hash(message)) % 10**6}.csv"
    targets.write_text(f"{header}\n{good}\n{row}\n")
    out = targets.with_suffix(".out.csv")
    argv = ["compensate", str(targets), "--result", str(d / "result.json"), "-o", str(out)] + flags
    assert identify_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0], err
    assert err[0].startswith(f"python -m identify compensate: error: {targets}:")
    assert not out.exists()
    if row_level:
        line = 2 if "radians" in message else 3
        assert f"{targets}:{line}:" in err[0]
        assert identify_main(argv + ["--keep-going"]) == 0
        rows = _read(out)
        assert len(rows) == 2 and message in rows[1]["status"]
        assert ("radians" in message) == (rows[0]["status"] != "ok")
    else:
        assert identify_main(argv + ["--keep-going"]) == 2


# --- the predicted error, over seeds ----------------------------------------------------------------

def test_predicted_error_of_cartesian_targets_is_the_actual_one_over_seeds(kr270, tmp_path):
    r"""E[(actual / predicted)^2] = 1 over seeds, shown by its two parts (the benchmark,
    benchmarks/compensation.py, shows the ratio itself over 100 seeds: per seed it is nearly one
    chi2(1), all targets sharing one parameter error, so a suite-sized sample cannot).

    (a) The true robot misses target k by :math:`J_k\,\delta x` (closed form, to second order):
        J_k = d TCP / dx at the corrected joints (the Jacobian of the predicted error), dx = estimate
        - truth of the robot parameters and tool points, known in simulation. Deterministic: allowed
        1 % + 1e-6 mm (second order ~ |dx|^2 ~ 1e-4 of the error). Catches the error of another TCP
        or tool frame (a TCP fixed in F instead of moved with the points).
    (b) dx has the predicted covariance C (at the true sigma: the output's C scaled by
        sigma^2 / sigma-hat^2; the scale itself is tested with the identification):
        sum over seeds of dx^T C^-1 dx ~ chi2(seeds * n_x), two-sided at 1e-3. Catches a covariance
        off by a factor 3 (chi2(198) at 1e-3: [146, 260] against 594 or 66) or missing the tool block.
    Together: predicted^2 = trace(J C J^T) = E|J dx|^2 = E actual^2. The command's column equals
    the prediction (checked on 5 targets).
    """
    from scipy import stats

    from identify.compensate import compensate_poses, model_from_result, predicted_tcp_error
    from model.unknowns import test_pose_jacobian

    seeds, n, sigma = 6, 60, 0.01
    q_program = _program(kr270, n, seed=77)
    R, p = tool_pose(kr270, ToolFrame.at(kr270.tcp), q_program)
    mahalanobis, n_x = 0.0, 0
    for seed in range(seeds):
        measurements, truth = simulate(kr270, PLAN, rng=np.random.default_rng(500 + seed), sigma=sigma)
        result = identify.identify(kr270, measurements)
        document = json.loads(json.dumps(identify.result_document(result, kr270)))
        m = model_from_result(document)
        corrected = compensate_poses(m, R, p, q_program)     # joint columns given: the program's branch
        assert all(s == "ok" for s in corrected.status)
        error = predicted_tcp_error(m, corrected.q)
        true_robot, true_tool = _true_tool(kr270, truth, None)
        miss = tool_pose(true_robot, true_tool, corrected.q)[1] - p
        u = m.unknowns
        rows = np.r_[u.parameter_slice, np.concatenate([np.arange(u.size)[u.point_slice(j)]
                                                         for j in u.point_indices])]
        dx = np.concatenate([(m.deviations - truth.deviations)[[kr270.parameter_index(name)
                                                                  for name in u.parameter_names]],
                             np.concatenate([m.tool_points[j - 1] - truth.tool_points[j - 1]
                                             for j in u.point_indices])])
        J = test_pose_jacobian(kr270, corrected.q, u, deviations=m.deviations, tool_points=m.tool_points)[:, :, rows]
        linear = -np.einsum("kia,a->ki", J, dx)          # estimate - truth = dx: the true robot misses by -J dx
        assert np.max(np.linalg.norm(miss - linear, axis=1) / (0.01 * np.linalg.norm(miss, axis=1) + 1e-6)) < 1
        C = m.covariance[np.ix_(rows, rows)] * sigma ** 2 / document["sigma"] ** 2
        np.testing.assert_allclose(np.sqrt(np.einsum("kia,ab,kib->k", J, C, J) * document["sigma"] ** 2
                                           / sigma ** 2), error, rtol=1e-9)
        mahalanobis += dx @ np.linalg.solve(C, dx)
        n_x += dx.size
        if seed == 0:
            _write_cartesian(tmp_path / "t.csv", R[:5], p[:5], "abc", q=q_program[:5])
            (tmp_path / "r.json").write_text(json.dumps(document))
            assert identify_main(["compensate", str(tmp_path / "t.csv"), "--result", str(tmp_path / "r.json"),
                                  "-o", str(tmp_path / "o.csv")]) == 0
            np.testing.assert_allclose([float(r["error"]) for r in _read(tmp_path / "o.csv")], error[:5],
                                       rtol=1e-5, atol=2e-6)
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], n_x)
    assert lo < mahalanobis < hi, (mahalanobis, lo, hi)


def test_joint_program_as_cartesian_output_and_position_only(exact, kr270, capsys):
    d, truth = exact
    q = _program(kr270, 6, seed=31)
    targets = d / "joints_in.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in q))
    result = str(d / "result.json")
    out = d / "joints_as_wpr.csv"
    assert identify_main(["compensate", str(targets), "--result", result, "--output", "cartesian",
                          "--orientation", "wpr", "-o", str(out)]) == 0
    rows = _read(out)
    assert list(rows[0]) == ["q1", "q2", "q3", "q4", "q5", "q6", "x", "y", "z", "w", "p", "r", "error", "dq_max",
                             "status"]
    R_cmd, p_cmd = _pose_columns(rows, "wpr")
    tool = ToolFrame.at(kr270.tcp)
    R_goal, p_goal = tool_pose(kr270, tool, q)
    controller = solve_pose(kr270, tool, R_cmd, p_cmd, _joints(rows))
    true_robot, true_tool = _true_tool(kr270, truth, None)
    R_true, p_true = tool_pose(true_robot, true_tool, controller.q)
    assert np.max(np.linalg.norm(p_true - p_goal, axis=1)) < 1e-6 and np.max(_angle_deg(R_true, R_goal)) < 1e-6
    # --position-only on Cartesian targets: the TCP on target, a smaller joint change than the full pose.
    cart = d / "pos_only.csv"
    _write_cartesian(cart, R_goal, p_goal, "abc", q=q)
    runs = {}
    for flag in ([], ["--position-only"]):
        o = d / f"pos_only_out{len(flag)}.csv"
        assert identify_main(["compensate", str(cart), "--result", result, "-o", str(o)] + flag) == 0
        runs[len(flag)] = _joints(_read(o))
    p_true = tool_pose(true_robot, true_tool, runs[1])[1]
    assert np.max(np.linalg.norm(p_true - p_goal, axis=1)) < 1e-6
    assert np.all(np.linalg.norm(runs[1] - q, axis=1) <= np.linalg.norm(runs[0] - q, axis=1) + 1e-9)
    capsys.readouterr()
    for flags, message in [(["--tcp", "1,2,3", "--tool-frame", "1,2,3,0,0,0"], "give one"),
                           (["--tcp", "1,2"], "--tcp '1,2': expected X,Y,Z"),
                           (["--user-frame", "0,0,0,0,0,0"], "--user-frame applies to Cartesian targets"),
                           (["--output", "cartesian"], "choose the columns to write with --orientation")]:
        assert identify_main(["compensate", str(targets), "--result", result] + flags) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err


def test_a_production_tcp_is_not_moved_by_the_measured_points(kr270):
    from identify.compensate import predicted_tcp_error
    from model.unknowns import Unknowns

    unknowns = Unknowns.build(kr270)
    q = _program(kr270, 4, seed=3)
    # Only tool point 2 uncertain (0.06 mm per axis): the measurement TCP (their centroid) moves by 1/3 of
    # it along each axis, sqrt(3) * 0.02 mm; a production TCP fixed in F does not move at all.
    C = np.zeros((unknowns.size, unknowns.size))
    C[unknowns.point_slice(2), unknowns.point_slice(2)] = np.eye(3) * 0.06 ** 2
    m = CalibratedModel(kr270, np.zeros(18), kr270.tool_points.copy(), unknowns, C)
    np.testing.assert_allclose(predicted_tcp_error(m, q), np.sqrt(3) * 0.02, rtol=1e-6)
    np.testing.assert_array_equal(predicted_tcp_error(m, q, tcp=[250.0, 30.0, -40.0]), 0.0)
    # Only px1 (a pure translation along base x after joint 1): any TCP moves by its std.
    C = np.zeros((unknowns.size, unknowns.size))
    C[unknowns.index("px1"), unknowns.index("px1")] = 0.03 ** 2
    m = CalibratedModel(kr270, np.zeros(18), kr270.tool_points.copy(), unknowns, C)
    np.testing.assert_allclose(predicted_tcp_error(m, q, tcp=[250.0, 30.0, -40.0]), 0.03, rtol=1e-12)


# --- inverse kinematics ------------------------------------------------------------------------------

def test_task_jacobian_is_the_finite_difference_of_the_tool_pose(kr270):
    from model.inverse_kinematics import task_jacobian
    from model.rotations import vector_from_rotation

    q = _program(kr270, 3, seed=11)
    tool = ToolFrame(_frame(TOOL_FRAME)[0], np.array([310.5, -12.0, 85.25]))
    A = task_jacobian(kr270, q, tool.origin, False, 1000.0)
    h = 1e-5                                                            # deg
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Rp, pp = tool_pose(kr270, tool, q + dq)
        Rm, pm = tool_pose(kr270, tool, q - dq)
        np.testing.assert_allclose(A[:, :3, j], (pp - pm) / (2 * h), atol=1e-5)        # mm/deg
        rot = vector_from_rotation(Rp @ np.swapaxes(Rm, 1, 2)) / (2 * h)               # rad/deg
        np.testing.assert_allclose(A[:, 3:, j], 1000.0 * rot, atol=1e-5)


def test_continuity_blocks_give_the_row_after_row_rule(kr270):
    """branch_solutions (blocks of rows solved together) = the rule written out: the first row's
    multi-start solution nearest mid-range, each later row Newton from the previous row's solution."""
    from model.inverse_kinematics import branch_solutions, multi_start, wrap_into_limits

    # A smooth stretch, unrelated targets (blocks settle row by row there), a smooth stretch again.
    q = np.concatenate([_path(kr270, 400)[::20], _program(kr270, 5, seed=8), _path(kr270, 100)[50:56]])
    tool = ToolFrame.at(kr270.tcp)
    R, p = tool_pose(kr270, tool, q)
    got = branch_solutions(kr270, tool, R, p)
    assert np.all(got.converged)
    mid = kr270.joint_limits.mean(axis=1)
    expected = [multi_start(kr270, tool, R[:1], p[:1], mid[None, :]).q[0]]
    for k in range(1, len(q)):
        step = solve_pose(kr270, tool, R[k:k + 1], p[k:k + 1], expected[-1][None, :])
        assert step.converged[0]
        expected.append(wrap_into_limits(kr270, step.q)[0])
    expected = np.array(expected)
    np.testing.assert_allclose(got.q, expected, atol=1e-6)
