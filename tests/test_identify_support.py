"""Simulated laser-tracker data for the identify tests, built from ``Robot.positions`` alone.

``simulate_measurements`` draws true deviations, tool points and station poses,
and measures y = t + R p(q; pi, u) + noise; the tests of this module check the
simulator itself against an independent evaluation (homogeneous 4x4 products).
"""

from dataclasses import dataclass

import numpy as np

import model
from identify.measurements import Measurements
from model.kinematics import DEG
from model.rotations import vector_from_rotation


@dataclass
class SimulatedTruth:
    deviations: np.ndarray          # (n_params,) [mm, deg]
    tool_points: np.ndarray         # (n_points, 3) [mm in F]
    station_poses: list             # [(R, t)] per station
    sigma: float

    def x_error(self, result):
        """estimate - truth in x layout, stations as small rotations [deg] in the tracker frame."""
        u = result.unknowns
        d = np.zeros(u.size)
        for k, name in enumerate(u.parameter_names):
            d[k] = result.deviations[name] - self.deviations[result.robot.parameter_index(name)]
        for s, sid in enumerate(u.station_ids):
            R, t = result.station_poses[sid]
            R0, t0 = self.station_poses[s]
            sl = u.station_slice(sid)
            d[sl.start:sl.start + 3] = t - t0
            d[sl.start + 3:sl.stop] = vector_from_rotation(R @ R0.T) / DEG
        for j in u.point_indices:
            d[u.point_slice(j)] = result.tool_points[j - 1] - self.tool_points[j - 1]
        return d


def random_rotation(rng):
    """Uniformly distributed rotation matrix (random unit quaternion)."""
    a, b, c, d = rng.normal(size=4)
    n = np.sqrt(a * a + b * b + c * c + d * d)
    a, b, c, d = a / n, b / n, c / n, d / n
    return np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                     [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                     [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])


def random_station(rng, distance=(2500.0, 5000.0)):
    """A tracker metres away from the base, arbitrarily rotated: y = t + R p with t = -R c."""
    R = random_rotation(rng)
    c = rng.normal(size=3)
    c *= rng.uniform(*distance) / np.linalg.norm(c)
    return R, -R @ c


def feasible_configurations(robot, n, rng):
    """``n`` configurations uniform in the joint limits with every point inside the work cell."""
    lim = robot.joint_limits
    out = []
    while len(out) < n:
        q = rng.uniform(lim[:, 0], lim[:, 1], size=(4 * n, robot.n_joints))
        out.extend(q[robot.within_workcell(q)][: n - len(out)])
    return np.array(out)


def simulate_measurements(robot, rng, *, n_configs=30, q=None, sigma=0.05, deviation_std=(0.5, 0.03),
                          tool_std=0.5, n_stations=1, missing=0.0, tracker_noise=None, deviations=None,
                          base_known=False, tool_known=False, stations=None):
    """Measurements and truth; rows (config, point) in order, stations in contiguous blocks."""
    if q is None:
        q = feasible_configurations(robot, n_configs, rng)
    K = q.shape[0]
    if deviations is None:
        deviations = np.array([rng.normal(0.0, deviation_std[0] if unit == "mm" else deviation_std[1])
                               for unit in robot.parameter_units])
    deviations = robot.deviation_vector(deviations)
    u = robot.tool_points.copy()
    if not tool_known:
        u = u + rng.normal(0.0, tool_std, size=u.shape)
    if stations is None:
        stations = ([(np.eye(3), np.zeros(3))] * n_stations if base_known
                    else [random_station(rng) for _ in range(n_stations)])
    p = robot.positions(q, deviations, points=u)                    # (K, n_points, 3)
    n_pts = robot.n_points
    config = np.repeat(np.arange(K), n_pts)
    point = np.tile(np.arange(1, n_pts + 1), K)
    station = (config * len(stations)) // K
    Rs = np.stack([R for R, _ in stations])[station]
    ts = np.stack([t for _, t in stations])[station]
    y = ts + np.einsum("rab,rb->ra", Rs, p.reshape(-1, 3))
    if tracker_noise is not None:
        A, B, C = tracker_noise
        d = np.linalg.norm(y, axis=1)
        ell = y / d[:, None]
        s = B + 1e-6 * C * d
        g = rng.normal(size=y.shape)
        radial = np.einsum("ri,ri->r", ell, g)
        noise = s[:, None] * (g - radial[:, None] * ell) + (A * radial)[:, None] * ell
    else:
        noise = rng.normal(0.0, sigma, size=y.shape)
    keep = np.ones(config.size, dtype=bool)
    if missing:
        drop = rng.choice(config.size, size=int(round(missing * config.size)), replace=False)
        keep[drop] = False
    m = Measurements(config_ids=tuple(f"c{k + 1}" for k in range(K)), q=q,
                     station_ids=tuple(f"S{s + 1}" for s in range(len(stations))),
                     config=config[keep], point=point[keep], station=station[keep], xyz=(y + noise)[keep],
                     source="<simulated>", has_station_column=len(stations) > 1)
    return m, SimulatedTruth(deviations, u, stations, sigma)


def _homogeneous(robot, q, deviations, u):
    """Independent forward kinematics: product of 4x4 elementary transforms."""
    T = np.eye(4)
    for e in robot.chain:
        value = e.value
        if e.joint is not None:
            value += e.direction * q[e.joint - 1]
        if e.param is not None:
            value += deviations[robot.parameter_index(e.param)]
        A = np.eye(4)
        if e.kind == "T":
            A[e.axis, 3] = value
        else:
            i, j = (e.axis + 1) % 3, (e.axis + 2) % 3
            c, s = np.cos(value * DEG), np.sin(value * DEG)
            A[i, i], A[i, j], A[j, i], A[j, j] = c, -s, s, c
        T = T @ A
    return T[:3, :3] @ u + T[:3, 3]


def test_simulated_rows_follow_the_measurement_model():
    robot = model.load_robot("kr270")
    rng = np.random.default_rng(0)
    m, truth = simulate_measurements(robot, rng, n_configs=5, sigma=0.0, n_stations=2, missing=0.2)
    for r in range(m.n_rows):
        R, t = truth.station_poses[m.station[r]]
        p = _homogeneous(robot, m.q[m.config[r]], truth.deviations, truth.tool_points[m.point[r] - 1])
        np.testing.assert_allclose(m.xyz[r], t + R @ p, atol=1e-9)
    assert m.n_rows == 15 - 3
    assert np.all(robot.within_workcell(m.q))


def test_simulated_tracker_noise_has_the_stated_covariance():
    robot = model.load_robot("kr270")
    rng = np.random.default_rng(1)
    q = np.tile(feasible_configurations(robot, 1, rng), (4000, 1))
    station = [random_station(rng)]
    m0, _ = simulate_measurements(robot, np.random.default_rng(2), q=q, sigma=0.0, stations=station,
                                  deviations=np.zeros(18), tool_known=True)
    m1, _ = simulate_measurements(robot, np.random.default_rng(2), q=q, stations=station,
                                  deviations=np.zeros(18), tool_known=True, tracker_noise=(0.2, 0.01, 10.0))
    e = (m1.xyz - m0.xyz)[m1.point == 1]
    y = m0.xyz[m0.point == 1][0]
    ell = y / np.linalg.norm(y)
    radial = e @ ell
    transverse = e - radial[:, None] * ell
    s = 0.01 + 1e-5 * np.linalg.norm(y)
    assert abs(np.std(radial) / 0.2 - 1.0) < 0.05
    assert abs(np.sqrt(np.mean(np.sum(transverse**2, axis=1)) / 2.0) / s - 1.0) < 0.05
