"""The KR-270 design with SPEC's defaults (Section 7.2): certified, feasible, better than the rest."""

import numpy as np
import pytest

import doe
from doe.information import plan_rho0
from doe.optimal_design import tradeoff
from model import load_robot
from model.unknowns import Unknowns


@pytest.fixture(scope="module")
def kr270():
    return load_robot("kr270")


@pytest.fixture(scope="module")
def default_design():
    # SPEC defaults: test pose of the robot file, N = 18, sigma = 0.01 mm, K = 10,000, seed 0.
    return doe.design("kr270")


def test_defaults_are_specs(default_design):
    r = default_design
    assert (r.measurements, r.sigma, r.candidates, r.criterion) == (18, 0.01, 10000, "test-pose")
    assert len(r.unknowns) == 33 and r.plan.measurements == 18 and r.plan.poses == r.poses


def test_relaxation_is_certified(default_design):
    assert default_design.efficiency >= 0.999
    assert default_design.relaxation.status == "optimal"
    assert default_design.relaxation.solver.startswith("CLARABEL")


def test_plan_within_two_percent_of_its_bound_or_below(default_design):
    r = default_design
    assert r.rho0 <= 1.02 * r.bound
    # The exact plan on the candidates cannot beat the relaxation over them (certified optimum).
    assert r.unrefined_rho0 >= r.bound * np.sqrt(r.bound_efficiency) * (1 - 1e-9)
    # Refinement is only accepted when it improves.
    assert r.rho0 <= r.unrefined_rho0


def test_every_pose_within_limits_and_box(default_design, kr270):
    # The default 2 deg joint margin (SPEC, Design feasibility) holds for the plan written and the
    # D-optimal comparison plan: the issue saw q2 = -145 (the limit) six times in the default plan.
    lim = kr270.joint_limits
    for q in (default_design.plan.q, default_design.d_optimal_plan.q):
        assert np.all(q >= lim[:, 0] + 2.0 - 1e-9) and np.all(q <= lim[:, 1] - 2.0 + 1e-9)
        lo, hi = kr270.workcell
        p = kr270.positions(q)
        assert np.all((p >= lo) & (p <= hi))


def _eq34_with_station_and_tool(robot, q, repeats, q0, sigma):
    """SPEC's rho0 [mm] written out here, without doe or model.unknowns.

    x = (pi, station t [mm], station small rotation r [rad], tool points u_1..u_n [mm]); at the
    nominal values (station = identity) y_ij = t + p_ij + r x p_ij with p_ij = p_F + R_F u_j, so
    H_ij = [dp_ij/dpi, I, -[p_ij]x, R_F in u_j's columns].  The TCP (the points' centroid) moves
    by R_F times the mean of the point moves.  The station's rotation unit does not matter: J0
    has zero station columns.
    """
    n_pts, n_par = robot.n_points, len(robot.parameter_names)
    n = n_par + 6 + 3 * n_pts
    Jp = robot.parameter_jacobian(q)                           # (K, n_pts, 3, n_par)
    R_F, _ = robot.flange_pose(q)
    p = robot.positions(q)                                     # (K, n_pts, 3)
    M = np.zeros((n, n))
    for k in range(q.shape[0]):
        for j in range(n_pts):
            H = np.zeros((3, n))
            H[:, :n_par] = Jp[k, j]
            H[:, n_par:n_par + 3] = np.eye(3)
            x, y, z = p[k, j]
            H[:, n_par + 3:n_par + 6] = -np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
            H[:, n_par + 6 + 3 * j:n_par + 9 + 3 * j] = R_F[k]
            M += repeats[k] * H.T @ H
    J0 = np.zeros((3, n))
    J0[:, :n_par] = robot.parameter_jacobian(q0[None], points=robot.tcp[None])[0, 0]
    R0, _ = robot.flange_pose(q0[None])
    for j in range(n_pts):
        J0[:, n_par + 6 + 3 * j:n_par + 9 + 3 * j] = R0[0] / n_pts
    return sigma * np.sqrt(np.trace(J0 @ np.linalg.solve(M, J0.T)))


def test_reported_rho0_is_eq34_of_the_plan_file(default_design, kr270, tmp_path):
    # The plan as written to plan.csv (6 decimals), read back with the csv module, evaluated by
    # eq. 34 written out in the test: catches a rho0 of another plan (before refinement or
    # rounding), a wrong J0 of the TCP, or a plan file that is not the design's.
    import csv

    from doe.plan import plan_to_csv

    assert np.allclose(kr270.tcp, kr270.tool_points.mean(axis=0), atol=1e-6)   # centroid TCP
    rows = list(csv.DictReader(plan_to_csv(default_design.plan).splitlines()))
    q = np.array([[float(r[f"q{k}"]) for k in range(1, 7)] for r in rows])
    repeats = np.array([int(r["repeats"]) for r in rows])
    assert repeats.sum() == 18
    expected = _eq34_with_station_and_tool(kr270, q, repeats, kr270.test_pose, 0.01)
    assert default_design.rho0 == pytest.approx(expected, rel=1e-6)


def test_better_than_random_and_d_optimal(default_design, kr270):
    r = default_design
    assert r.rho0 < r.d_optimal_rho0 < r.random_rho0
    # The D-optimal plan is D-better: its parameter covariance determinant is smaller.
    space = r.context
    assert space.plan_criteria(r.d_optimal_plan)["D"] < r.plan_criteria["D"]
    # An independent random plan of 18 candidates is worse than the designed one.
    rng = np.random.default_rng(11)
    q = space.q[rng.choice(space.K, 18, replace=False)]
    assert plan_rho0(kr270, q, np.ones(18), Unknowns.build(kr270), kr270.test_pose[None], 0.01) > r.rho0


def test_design_document_has_specs_fields(default_design):
    doc = doe.design_document(default_design)
    # `notes` (the printed note: lines) is there only when the design has any; it carries no numbers.
    assert doc.pop("notes", list(default_design.messages)) == list(default_design.messages)
    assert set(doc) == {"schema_version", "rho0", "bound", "efficiency", "measurements", "poses",
                        "sigma", "criterion", "candidates", "time_s", "random_rho0", "d_optimal_rho0",
                        "feasibility"}
    assert doc["feasibility"] == {"joint_margin": 2.0, "workcell_margin_mm": 0.0, "keep_out": 0,
                                  "link_radius_mm": 50.0}
    assert doc["schema_version"] == 1 and doc["rho0"] == default_design.rho0


def test_tradeoff_for_18_measurements(default_design):
    rows = tradeoff(default_design)
    assert [row["poses"] for row in rows] == [5, 6, 9, 18]
    assert [row["repeats"] for row in rows] == [[4, 4, 4, 3, 3], [3] * 6, [2] * 9, [1] * 18]
    rho = np.array([row["rho0"] for row in rows])
    assert np.all(np.isfinite(rho))
    # Section 6.3: repeating a few optimal poses costs little once m is well above its minimum
    # (5 here, for 33 unknowns): within 10 % from m = 9. m = 6 once showed 3.54 um (within 6 %),
    # but that plan's M had condition 1e9 and its Monte-Carlo rho0 was 43 um.  The bound for
    # m = 6 comes from an independent Monte Carlo (doe.evaluate) of the trade-off's m = 6 plan (default margins,
    # 1,000 trials, seed 11): 3.851 um +- 0.051 (SE) against the predicted 3.836 um, i.e. the
    # m = 6 plan really costs 13.5 % +- 1.5 %; 3.29 SE above that is 1.19 x the default rho0.
    # A plan predicted cheaper than that again must first be confirmed by Monte Carlo.
    assert np.all(rho[2:] <= 1.10 * default_design.rho0)
    assert rho[1] <= 1.19 * default_design.rho0
    assert rho[0] > rho[-1]


def test_known_base_and_tool_is_eq34(kr270):
    # With base and tool known: rho0^2 = sigma^2 trace(J0 (sum J_i^T J_i)^-1 J0^T), J from the
    # parameter Jacobian of the three points and of the TCP (eq. 34), independent of Unknowns.
    r = doe.design(kr270, known=("base", "tool"), candidates=2000, seed=1)
    assert len(r.unknowns) == 18 and r.efficiency >= 0.999
    J = kr270.parameter_jacobian(r.plan.expanded()).reshape(-1, 18)
    J0 = kr270.parameter_jacobian(kr270.test_pose[None], points=kr270.tcp[None])[0, 0]
    rho0 = 0.01 * np.sqrt(np.trace(J0 @ np.linalg.solve(J.T @ J, J0.T)))
    assert r.rho0 == pytest.approx(rho0, rel=1e-8)
    assert r.rho0 <= 1.02 * r.bound
