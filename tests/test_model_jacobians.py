"""Finite-difference checks of every analytic Jacobian block at random configurations.

Central differences with step h = 1e-3 (deg or mm): the truncation error is
O(h^2) ~ 1e-10 relative for angles (h = 1.7e-5 rad) and zero for translations,
the rounding error ~ eps |p| / h ~ 1e-9 mm against derivatives of order 1-50
mm per unit, so a relative error of 1e-6 leaves two orders of margin and still
catches any wrong sign, lever arm or unit (a deg/rad slip is 57x).
"""

from pathlib import Path

import numpy as np
import pytest

import model
from model.identifiability import random_configurations
from model.reduction import load_structure, reduce_structure
from model.rotations import rotation_from_vector, vector_from_rotation
from model.tool import moved_tcp
from model.unknowns import Unknowns, measurement_jacobian
from model.unknowns import test_pose_jacobian as tcp_jacobian  # not collected by pytest

DATA = Path(__file__).parent / "data"
DEG = np.pi / 180.0
STEP = 1e-3   # deg or mm
RTOL = 1e-6


def _generated(name):
    return reduce_structure(load_structure(DATA / f"{name}_structure.toml"), n_configs=30).robot


ROBOTS = {
    "kr270": lambda: model.load_robot("kr270"),
    "planar2r": lambda: model.load_robot("planar2r"),
    "stanford": lambda: _generated("stanford"),   # prismatic joint 3
    "gantry": lambda: _generated("gantry"),       # three prismatic joints, one with direction -1
}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def robot(request):
    return ROBOTS[request.param]()


def assert_columns_close(analytic, numeric, rtol=RTOL):
    """Relative error of each column (last axis), over all leading axes, below ``rtol``."""
    a = np.asarray(analytic).reshape(-1, np.shape(analytic)[-1])
    n = np.asarray(numeric).reshape(a.shape)
    norms = np.linalg.norm(a, axis=0)
    floor = 1e-9 * max(norms.max(), 1.0)   # a column that is zero analytically must be zero numerically
    err = np.linalg.norm(n - a, axis=0) / np.maximum(norms, floor)
    assert err.max() < rtol, f"worst column {int(err.argmax())}: relative error {err.max():.2e}"
    return err.max()


def central_difference(f, x0, step=STEP):
    """Derivative of f (array-valued) with respect to each entry of x0: last axis = entry."""
    cols = []
    for k in range(x0.size):
        e = np.zeros_like(x0)
        e.flat[k] = step
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * step))
    return np.stack(cols, axis=-1)


def _state(robot, seed):
    """Random configurations within limits and random deviations (0.5 mm, 0.05 deg)."""
    rng = np.random.default_rng(seed)
    q = random_configurations(robot, 5, rng)
    scale = np.array([0.5 if u == "mm" else 0.05 for u in robot.parameter_units])
    dev = rng.normal(size=len(robot.parameter_names)) * scale
    return rng, q, dev


def test_parameter_jacobian(robot):
    _, q, dev = _state(robot, 1)
    points = robot.tool_points + [[3.0, -2.0, 5.0]]
    J = robot.parameter_jacobian(q, dev, points)
    num = central_difference(lambda d: robot.positions(q, d, points), dev)
    assert J.shape == (5, robot.n_points, 3, len(robot.parameter_names))
    assert_columns_close(J, num)


def test_joint_jacobian(robot):
    _, q, dev = _state(robot, 2)
    J = robot.joint_jacobian(q, dev)
    num = np.stack([central_difference(lambda qk: robot.positions(qk[None], dev)[0], qk) for qk in q])
    assert_columns_close(J, num)


def numeric_flange_twist(robot, q, dev, step=STEP):
    """Central differences of the flange pose in each joint: (K, 6, n_joints), origin [mm per unit]
    over rotation vector [rad per unit]."""
    num = np.empty((q.shape[0], 6, robot.n_joints))
    for i, qk in enumerate(q):
        for k in range(robot.n_joints):
            e = np.zeros(robot.n_joints)
            e[k] = step
            Rp, op = robot.flange_pose(qk + e, dev)
            Rm, om = robot.flange_pose(qk - e, dev)
            num[i, :3, k] = (op[0] - om[0]) / (2 * step)
            num[i, 3:, k] = vector_from_rotation(Rp[0] @ Rm[0].T) / (2 * step)
    return num


def test_flange_twist(robot):
    _, q, dev = _state(robot, 3)
    assert_columns_close(robot.flange_joint_jacobian(q, dev), numeric_flange_twist(robot, q, dev))


def _stations(rng, n):
    return [(rotation_from_vector(rng.normal(size=3)), rng.normal(size=3) * 1000.0) for _ in range(n)]


def _measured(robot, q, dev, u, stations, station_of_config):
    """y_ij = t_s + R_s (p_F + R_F u_j): shape (K, n_points, 3) [mm]."""
    R_F, o_F = robot.flange_pose(q, dev)
    p = o_F[:, None] + np.einsum("kab,nb->kna", R_F, u)
    R = np.stack([stations[s][0] for s in station_of_config])
    t = np.stack([stations[s][1] for s in station_of_config])
    return t[:, None] + np.einsum("kab,knb->kna", R, p)


def test_measurement_jacobian_every_block(robot):
    rng, q, dev = _state(robot, 4)
    stations = _stations(rng, 2)
    which = np.array([0, 1, 0, 1, 1])
    u0 = robot.tool_points + rng.normal(size=robot.tool_points.shape)
    unknowns = Unknowns.build(robot, known=(), station_ids=("A", "B"))
    H = measurement_jacobian(robot, q, unknowns, deviations=dev, tool_points=u0,
                             station_of_config=which, station_poses=stations)
    assert H.shape == (5, robot.n_points, 3, unknowns.size)

    def y(x):
        d = dev + x[unknowns.parameter_slice]
        u = u0.copy()
        for j in unknowns.point_indices:
            u[j - 1] += x[unknowns.point_slice(j)]
        moved = []
        for s, sid in enumerate(unknowns.station_ids):
            b = x[unknowns.station_slice(sid)]
            R, t = stations[s]
            moved.append((rotation_from_vector(b[3:] * DEG) @ R, t + b[:3]))
        return _measured(robot, q, d, u, moved, which)

    num = central_difference(y, np.zeros(unknowns.size))
    blocks = {"parameters": unknowns.parameter_slice,
              "station A translation": slice(unknowns.station_slice("A").start, unknowns.station_slice("A").start + 3),
              "station A rotation": slice(unknowns.station_slice("A").start + 3, unknowns.station_slice("A").stop),
              "station B": unknowns.station_slice("B"),
              "tool points": slice(unknowns.point_slice(1).start, unknowns.size)}
    for name, cols in blocks.items():
        assert_columns_close(H[..., cols], num[..., cols]), name
    # A configuration measured from station A does not depend on station B.
    assert np.all(H[which == 0][..., unknowns.station_slice("B")] == 0.0)


def test_tool_point_jacobian_is_flange_rotation(robot):
    _, q, dev = _state(robot, 5)
    J = robot.tool_point_jacobian(q, dev)
    num = central_difference(lambda u: robot.positions(q, dev, u[None])[:, 0], np.array([10.0, -20.0, 30.0]))
    assert_columns_close(J, num)


@pytest.mark.parametrize("tcp_offset", [np.zeros(3), np.array([40.0, -25.0, 60.0])],
                         ids=["centroid", "off-centroid"])
def test_test_pose_jacobian(robot, tcp_offset):
    rng, q, dev = _state(robot, 6)
    if robot.n_points >= 3:
        u_nom = robot.tool_points
    else:   # give planar2r and friends a tool on which an off-centroid TCP means something
        u_nom = np.array([[100.0, 0.0, 0.0], [0.0, 80.0, 10.0], [-60.0, -30.0, 50.0], [20.0, 10.0, -70.0]])
    r = robot.replace(tool_points=u_nom, tcp=u_nom.mean(axis=0) + tcp_offset)
    unknowns = Unknowns.build(r, known=())

    def tcp_position(x, u_base):
        d = dev + x[unknowns.parameter_slice]
        u = u_base.copy()
        for j in unknowns.point_indices:
            u[j - 1] += x[unknowns.point_slice(j)]
        tcp = moved_tcp(r.tool_points, r.tcp, u)
        return r.positions(q, d, tcp[None])[:, 0]

    x0 = np.zeros(unknowns.size)
    # At the nominal tool points, and at points moved rigidly (the estimate of a rigid tool).
    R = rotation_from_vector(rng.normal(size=3) * 0.05)
    u_moved = u_nom @ R.T + rng.normal(size=3)
    for tool_points in (None, u_moved):
        u_base = u_nom if tool_points is None else u_moved
        J0 = tcp_jacobian(r, q, unknowns, deviations=dev, tool_points=tool_points)
        num = central_difference(lambda x: tcp_position(x, u_base), x0)
        stations = unknowns.station_slice("S1")
        assert np.all(J0[..., stations] == 0.0)
        keep = np.ones(unknowns.size, dtype=bool)
        keep[stations] = False
        assert_columns_close(J0[..., keep], num[..., keep])
