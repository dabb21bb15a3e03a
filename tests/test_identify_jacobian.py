"""The exact linearisation of eq. (12) used by identification, against finite differences."""

import numpy as np
import pytest

import model
from identify.initial_guess import initial_estimate
from identify.noise import tracker_covariance, whitening
from identify.problem import Estimate, IdentificationProblem
from model.rotations import rotation_from_vector
from model.unknowns import Unknowns, measurement_jacobian
from test_identify_support import random_rotation, simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _random_estimate(robot, m, rng):
    n_st = len(m.station_ids)
    return Estimate(rng.normal(0, 0.5, len(robot.parameter_names)),
                    np.stack([random_rotation(rng) for _ in range(n_st)]),
                    rng.normal(0, 3000, (n_st, 3)),
                    robot.tool_points + rng.normal(0, 1.0, robot.tool_points.shape))


@pytest.mark.parametrize("tracker_noise", [None, (0.05, 0.01, 5.0)])
def test_jacobian_matches_central_differences_of_the_retraction(kr270, tracker_noise):
    rng = np.random.default_rng(10)
    m, _ = simulate_measurements(kr270, rng, n_configs=6, n_stations=2, missing=0.25)
    unknowns = Unknowns.build(kr270, station_ids=m.station_ids)
    problem = IdentificationProblem(kr270, m, unknowns, whitening(m.xyz, tracker_noise))
    est = _random_estimate(kr270, m, rng)
    r, H = problem.linearize(est)
    h = 1e-5
    fd = np.empty_like(H)
    for k in range(unknowns.size):
        e = np.zeros(unknowns.size)
        e[k] = h
        rp = problem.whiten(problem.residuals(problem.retract(est, e)))
        rm = problem.whiten(problem.residuals(problem.retract(est, -e)))
        fd[:, k] = -(rp - rm) / (2 * h)   # r = L (y - f): dr/dx = -H
    np.testing.assert_allclose(r, problem.whiten(problem.residuals(est)), atol=1e-12)
    scale = np.abs(H).max(axis=0)
    np.testing.assert_allclose(fd / scale, H / scale, atol=1e-6)


def test_jacobian_agrees_with_the_model_layer_when_stations_are_per_config(kr270):
    rng = np.random.default_rng(11)
    m, _ = simulate_measurements(kr270, rng, n_configs=4, n_stations=2)
    unknowns = Unknowns.build(kr270, station_ids=m.station_ids)
    problem = IdentificationProblem(kr270, m, unknowns)
    est = _random_estimate(kr270, m, rng)
    _, H = problem.linearize(est)
    station_of_config = np.array([m.station[m.config == c][0] for c in range(m.n_configs)])
    ref = measurement_jacobian(kr270, m.q, unknowns, deviations=est.deviations, tool_points=est.tool_points,
                               station_of_config=station_of_config,
                               station_poses=list(zip(est.station_rotations, est.station_translations)))
    np.testing.assert_allclose(H.reshape(m.n_rows, 3, -1), ref[m.config, m.point - 1], atol=1e-9)


def test_whitening_is_the_inverse_square_root_of_the_tracker_covariance():
    rng = np.random.default_rng(12)
    y = rng.normal(0, 3000, (20, 3))
    noise = (0.03, 0.008, 12.0)
    L = whitening(y, noise)
    S = tracker_covariance(y, noise)
    np.testing.assert_allclose(np.einsum("rba,rbc,rcd->rad", L, L, S), np.broadcast_to(np.eye(3), S.shape),
                               atol=1e-9)
    ell = y[0] / np.linalg.norm(y[0])
    assert ell @ S[0] @ ell == pytest.approx(0.03**2)
    transverse = np.cross(ell, [0.0, 0.0, 1.0])
    transverse /= np.linalg.norm(transverse)
    assert transverse @ S[0] @ transverse == pytest.approx((0.008 + 12e-6 * np.linalg.norm(y[0]))**2)


@pytest.mark.parametrize("angle_deg", [0.0, 95.0, 179.0])
def test_initial_stations_from_kabsch_for_any_rotation_and_distance(kr270, angle_deg):
    rng = np.random.default_rng(13)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = rotation_from_vector(axis * np.radians(angle_deg))
    t = np.array([4200.0, -3100.0, 1800.0])
    m, truth = simulate_measurements(kr270, rng, n_configs=12, stations=[(R, t)], sigma=0.05)
    unknowns = Unknowns.build(kr270, station_ids=m.station_ids)
    est = initial_estimate(kr270, m, unknowns)
    # The nominal model is off by ~1 mm; the closed-form start is that close, whatever the rotation.
    assert np.linalg.norm(est.station_translations[0] - t) < 10.0
    dR = est.station_rotations[0] @ R.T
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.2
    assert np.max(np.abs(est.tool_points - truth.tool_points)) < 2.0
