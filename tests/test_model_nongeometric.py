"""Non-geometric joint terms (gravity compliance, harmonics): closed forms, analytic Jacobians
against central differences, the numerical duplicate check, the robot file round trip.

Finite differences: step 1e-3 deg or mm (or deg/kN·m for a compliance, whose
basis is a torque of ~1e-2 kN·m, so the step moves a joint by ~1e-5 deg); the
model is linear in each coefficient (truncation zero) and smooth in q
(truncation ~1e-10 relative), rounding ~1e-9 mm: relative error 1e-6 leaves
two orders of margin and catches a wrong sign, lever arm, missing chain-rule
term of the torque (its size is c * dtau/dq ~ 1e-3 of the joint's own column,
set large here so that it is ~10 %) or a deg/rad slip (57x).
"""

import numpy as np
import pytest

import model
from model.identifiability import random_configurations
from model.nongeometric import G0
from model.robot_file import dump_robot_toml, robot_from_dict, robot_to_dict
from model.unknowns import Unknowns
from test_model_jacobians import assert_columns_close, central_difference, numeric_flange_twist


def kr270_with(nongeometric):
    document = robot_to_dict(model.load_robot("kr270"))
    document["nongeometric"] = nongeometric
    return robot_from_dict(document)


#: kr270 with link masses, a payload, a tilted gravity, compliance of joints 2, 3, 5 and
#: harmonics of joints 1, 4, 6; large nominal coefficients so that the torque's own
#: derivative is a visible part of the joint Jacobian.
HEAVY = {
    "gravity": [2, 3, 5],
    "harmonics": [{"joint": 1, "orders": [1, 2]}, {"joint": 4, "orders": [1]}, {"joint": 6, "orders": [3]}],
    "masses": [{"link": 2, "mass": 300.0, "com": [500.0, 20.0, -30.0]},
               {"link": 3, "mass": 150.0, "com": [400.0, -10.0, 60.0]},
               {"link": 5, "mass": 40.0, "com": [80.0, 15.0, 25.0]}],
    "payload": {"mass": 120.0, "com": [250.0, 30.0, -40.0]},
    "gravity_direction": [0.1, -0.05, -1.0],
    "values": {"c2": 0.05, "c3": -0.08, "c5": 0.3, "hs1_1": 0.02, "hc4_1": -0.03, "hs6_3": 0.01},
}


@pytest.fixture(scope="module")
def heavy():
    return kr270_with(HEAVY)


def _state(robot, seed):
    rng = np.random.default_rng(seed)
    q = random_configurations(robot, 5, rng)
    scale = np.array([0.5 if u == "mm" else 0.05 for u in robot.parameter_units])
    return q, rng.normal(size=len(robot.parameter_names)) * scale


def test_parameter_jacobian(heavy):
    q, dev = _state(heavy, 1)
    J = heavy.parameter_jacobian(q, dev)
    assert J.shape[-1] == len(heavy.parameter_names) == 18 + 3 + 8
    assert_columns_close(J, central_difference(lambda d: heavy.positions(q, d), dev))


def test_joint_jacobians(heavy):
    q, dev = _state(heavy, 2)
    J = heavy.joint_jacobian(q, dev)
    num = np.stack([central_difference(lambda qk: heavy.positions(qk[None], dev)[0], qk) for qk in q])
    assert_columns_close(J, num)
    assert_columns_close(heavy.flange_joint_jacobian(q, dev), numeric_flange_twist(heavy, q, dev))


def test_torque_derivatives(heavy):
    q, _ = _state(heavy, 3)
    ng = heavy.nongeometric
    num = np.stack([central_difference(lambda qk: ng.torques(qk[None])[0], qk) for qk in q])
    assert_columns_close(ng.torque_derivatives(q), num)


def test_torques_closed_form_vertical_two_link_arm():
    # planar2r in a vertical plane (gravity -y): a mass m at com (a, 0, 0) after joint 2 and the
    # payload M at the flange (px2 = 800 from joint 2) give, in N·mm,
    # tau2 = -g (m a + M 800) cos(q1 + q2), tau1 = tau2 - g (m + M) 1000 cos(q1).
    document = robot_to_dict(model.load_robot("planar2r"))
    document["nongeometric"] = {"masses": [{"link": 2, "mass": 7.0, "com": [300.0, 0.0, 0.0]}],
                                "payload": {"mass": 3.0}, "gravity_direction": [0.0, -1.0, 0.0]}
    robot = robot_from_dict(document)
    assert robot.nongeometric.gravity_joints == (1, 2)
    q = np.array([[30.0, -70.0], [-120.0, 45.0], [90.0, 0.0]])
    q1, q12 = np.radians(q[:, 0]), np.radians(q.sum(axis=1))
    tau2 = -G0 * (7.0 * 300.0 + 3.0 * 800.0) * np.cos(q12) * 1e-6
    tau1 = tau2 - G0 * 10.0 * 1000.0 * np.cos(q1) * 1e-6
    np.testing.assert_allclose(robot.nongeometric.torques(q), np.stack([tau1, tau2], axis=1),
                               rtol=1e-12, atol=1e-15)
    # Lumped: a unit mass at the origin of the last joint (the end of link 1), none about joint 2.
    document["nongeometric"] = {"gravity_direction": [0.0, -1.0, 0.0]}
    lumped = robot_from_dict(document)
    assert lumped.nongeometric.gravity_joints == (1,)
    np.testing.assert_allclose(lumped.nongeometric.torques(q)[:, 0], -G0 * 1000.0 * np.cos(q1) * 1e-6,
                               rtol=1e-12, atol=1e-15)


def test_default_gravity_joints():
    # kr270 with the lumped wrist mass: joint 1 is vertical and joints 4-6 pass through the wrist.
    assert kr270_with({}).nongeometric.gravity_joints == (2, 3)
    # planar2r with gravity along -z: every axis is vertical, no gravity model.
    document = robot_to_dict(model.load_robot("planar2r"))
    document["nongeometric"] = {}
    assert robot_from_dict(document).nongeometric is None


def test_compliance_deflects_joint_by_c_times_torque(heavy):
    # One definition: the flange of the robot with terms equals the geometric robot at q + n(q).
    q, _ = _state(heavy, 4)
    geometric = model.load_robot("kr270")
    ng = heavy.nongeometric
    n = ng.joint_offsets(q, ng.nominal)
    tau = ng.torques(q)
    np.testing.assert_allclose(n[:, 1], 0.05 * tau[:, 1], rtol=1e-12)
    dq = n * np.array(ng.directions)
    np.testing.assert_allclose(heavy.positions(q), geometric.positions(q + dq), atol=1e-9)


def test_duplicates_found_by_rank_not_by_rule():
    robot = kr270_with({"gravity": [], "harmonics": [{"joint": j, "orders": [0, 1]} for j in (2, 6)]})
    unknowns = Unknowns.build(robot)
    removed = dict(unknowns.removed)
    # A constant (cos of order 0) duplicates the joint offset dq2; sin of order 0 is zero; joint 6
    # has no offset parameter, its constant term is a rotation of the tool points.
    assert set(removed) == {"hs2_0", "hc2_0", "hs6_0", "hc6_0"}
    assert removed["hc2_0"] == "duplicates +1.00*dq2"
    assert removed["hs2_0"] == "moves no measurement"
    assert {"hs2_1", "hc2_1", "hs6_1", "hc6_1"} <= set(unknowns.parameter_names)


def test_robot_file_round_trip(heavy):
    import tomllib

    again = robot_from_dict(tomllib.loads(dump_robot_toml(heavy)))
    assert again.parameter_names == heavy.parameter_names
    q, dev = _state(heavy, 5)
    np.testing.assert_array_equal(again.positions(q, dev), heavy.positions(q, dev))
    calibrated = heavy.with_deviations(dev)
    np.testing.assert_allclose(calibrated.positions(q), heavy.positions(q, dev), atol=1e-9)
    # The calibrated file keeps the torques of the nominal geometry (torque_geometry): same robot.
    reread = robot_from_dict(tomllib.loads(dump_robot_toml(calibrated)))
    np.testing.assert_allclose(reread.positions(q), calibrated.positions(q), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(reread.nongeometric.torques(q), heavy.nongeometric.torques(q))


@pytest.mark.parametrize("bad, match", [
    ({"gravity": [7]}, "joint index 1..6"),
    ({"harmonics": [{"joint": 2, "orders": [1, 1]}]}, "distinct integer orders"),
    ({"payload": {"mass": 5.0}}, "needs the link masses"),
    ({"values": {"c9": 1.0}}, "not a term of this model"),
    ({"masses": [{"link": 2, "mass": -1.0, "com": [0, 0, 0]}]}, "mass >= 0"),
    ({"spring": 1}, "unknown key"),
])
def test_robot_file_errors(bad, match):
    with pytest.raises(model.RobotFileError, match=match):
        kr270_with(bad)
