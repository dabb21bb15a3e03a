"""Forward kinematics against an independent product of 4x4 homogeneous matrices."""

from pathlib import Path

import numpy as np
import pytest

import model
from model.identifiability import random_configurations
from model.kinematics import evaluate_chain
from model.reduction import load_structure, reduce_structure
from model.robot import Robot

DATA = Path(__file__).parent / "data"
DEG = np.pi / 180.0


def homogeneous(transform, value):
    """Tx..Rz as a 4x4 matrix, [mm] or [deg], written out from the definition (SPEC)."""
    T = np.eye(4)
    a = "xyz".index(transform[1])
    if transform[0] == "T":
        T[a, 3] = value
        return T
    c, s = np.cos(value * DEG), np.sin(value * DEG)
    i, j = (a + 1) % 3, (a + 2) % 3
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def reference_pose(robot, q, deviations):
    d = robot.deviation_vector(deviations)
    index = {n: k for k, n in enumerate(robot.parameter_names)}
    poses = []
    for qk in q:
        T = np.eye(4)
        for e in robot.chain:
            value = e.value + (d[index[e.param]] if e.param else 0.0)
            if e.joint is not None:
                value += e.direction * qk[e.joint - 1]
            T = T @ homogeneous(e.transform, value)
        poses.append(T)
    return np.array(poses)


ROBOTS = {
    "kr270": lambda: model.load_robot("kr270"),
    "planar2r": lambda: model.load_robot("planar2r"),
    "gantry": lambda: reduce_structure(load_structure(DATA / "gantry_structure.toml"), n_configs=20).robot,
    "ur": lambda: reduce_structure(load_structure(DATA / "ur_structure.toml"), n_configs=20).robot,
}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_positions_and_flange_pose_match_4x4_products(name, monkeypatch):
    robot = ROBOTS[name]()
    monkeypatch.setattr(Robot, "chunk_size", 7)   # several chunks and a ragged last one
    rng = np.random.default_rng(21)
    q = random_configurations(robot, 23, rng)
    dev = rng.normal(size=len(robot.parameter_names))
    T = reference_pose(robot, q, dev)
    R, o = robot.flange_pose(q, dev)
    np.testing.assert_allclose(R, T[:, :3, :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(o, T[:, :3, 3], rtol=0, atol=1e-9)
    points = np.vstack([robot.tool_points, [[12.0, -7.0, 30.0]]])
    expected = np.einsum("kab,nb->kna", T[:, :3, :3], points) + T[:, None, :3, 3]
    np.testing.assert_allclose(robot.positions(q, dev, points), expected, rtol=0, atol=1e-9)
    # Chunking changes nothing.
    J_chunked = robot.parameter_jacobian(q, dev)
    twist_chunked = robot.flange_joint_jacobian(q, dev)
    monkeypatch.setattr(Robot, "chunk_size", 4096)
    np.testing.assert_allclose(robot.parameter_jacobian(q, dev), J_chunked, rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.flange_joint_jacobian(q, dev), twist_chunked, rtol=0, atol=1e-12)


def test_evaluate_chain_records_frames_before_elements():
    robot = model.load_robot("kr270")
    q = random_configurations(robot, 4, np.random.default_rng(2))
    kinds = [e.kind for e in robot.chain]
    axes = [e.axis for e in robot.chain]
    values = np.array([[e.value + (qk[e.joint - 1] if e.joint else 0.0) for e in robot.chain] for qk in q])
    ev = evaluate_chain(kinds, axes, values, record=[0, 5, 20])
    R, o = robot.flange_pose(q)
    np.testing.assert_allclose(ev.flange_rotation, R, atol=1e-12)
    np.testing.assert_allclose(ev.flange_origin, o, atol=1e-9)
    # Before element 0: the base frame; element 5 is joint 2 (Ry) after Tz 675, Rz q1, Tx 350.
    np.testing.assert_allclose(ev.axes[:, 0], [[0, 0, 1]] * 4, atol=1e-15)
    c, s = np.cos(q[:, 0] * DEG), np.sin(q[:, 0] * DEG)
    np.testing.assert_allclose(ev.axes[:, 1], np.stack([-s, c, 0 * c], axis=1), atol=1e-12)
    np.testing.assert_allclose(ev.origins[:, 1], np.stack([350 * c, 350 * s, 675 + 0 * c], axis=1), atol=1e-9)
