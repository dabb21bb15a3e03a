"""Solving eq. (13): exact recovery, several stations, bounds, two-step vs joint, fix/known, identifiability."""

import numpy as np
import pytest
import qpsolvers

import model
from identify import identify
from identify.plausibility import ImplausibleError
from model.errors import IdentifiabilityError, UserError
from model.unknowns import Unknowns
from test_identify_support import feasible_configurations, simulate_measurements
from thresholds import max_abs_z


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


@pytest.fixture(scope="module")
def two_station_data(kr270):
    return simulate_measurements(kr270, np.random.default_rng(20), n_configs=30, n_stations=2, missing=0.2)


def test_noise_free_data_give_the_truth_exactly(kr270):
    m, truth = simulate_measurements(kr270, np.random.default_rng(21), n_configs=20, sigma=0.0, n_stations=2)
    result = identify(kr270, m)
    assert result.converged
    err = truth.x_error(result)
    assert np.max(np.abs(err)) < 1e-7
    assert result.residuals["after"].overall.distance_max < 1e-7
    assert result.residuals["before"].overall.distance_rms > 0.1  # the nominal robot does not fit


def test_two_stations_with_a_fifth_of_the_points_missing(two_station_data, kr270):
    m, truth = two_station_data
    assert m.n_rows == 72 and len(set(m.station)) == 2
    result = identify(kr270, m)
    assert result.converged
    z = truth.x_error(result) / result.std
    # Each z is t(dof); max over the 39 unknowns, family-wise 1e-3.  Catches a covariance of the
    # wrong station block or an unscaled (sigma = 1) one.
    assert np.max(np.abs(z)) < max_abs_z(z.size, result.dof), dict(zip(result.names, np.round(z, 2)))
    assert result.dof == 3 * 72 - (18 + 12 + 9)
    # sigma^2 dof / 0.05^2 ~ chi2(177): two-sided at 1e-3 (sigma within about -17 % .. +19 %).
    # Catches sigma from the wrong degrees of freedom only when grossly wrong, e.g. divided by
    # the number of coordinates of one station, or not square-rooted.
    from scipy.stats import chi2
    lo, hi = np.sqrt(chi2.ppf([5e-4, 1 - 5e-4], result.dof) / result.dof) * 0.05
    assert lo < result.sigma < hi, (lo, result.sigma, hi)
    assert set(result.station_poses) == {"S1", "S2"}


def test_wide_bounds_change_nothing(two_station_data, kr270):
    m, _ = two_station_data
    free = identify(kr270, m)
    wide = {name: (-5.0, 5.0) for name in kr270.parameter_names}
    bounded = identify(kr270, m, bounds=wide)
    assert bounded.at_bound == set()
    np.testing.assert_allclose(bounded.estimate, free.estimate, rtol=0, atol=1e-9)
    np.testing.assert_allclose(bounded.covariance, free.covariance, rtol=1e-9, atol=1e-15)
    assert bounded.dof == free.dof


@pytest.fixture(scope="module")
def outside_bound_data(kr270):
    rng = np.random.default_rng(22)
    dev = np.array([rng.normal(0, 0.5 if u == "mm" else 0.03) for u in kr270.parameter_units])
    dev[kr270.parameter_index("px2")] = 0.8
    return simulate_measurements(kr270, rng, n_configs=30, deviations=dev)


@pytest.mark.parametrize("solver", qpsolvers.available_solvers)
def test_true_deviation_outside_its_bound_ends_on_the_bound(outside_bound_data, kr270, solver):
    m, _ = outside_bound_data
    result = identify(kr270, m, bounds={"px2": (-0.3, 0.3)}, qp_solver=solver)
    assert result.converged
    assert result.at_bound == {"px2"}
    assert result.deviations["px2"] == pytest.approx(0.3, abs=1e-12)
    k = result.index("px2")
    assert result.std[k] == 0.0 and np.all(result.covariance[k] == 0.0)
    # KKT: the bounded optimum is the fit with px2 held at its bound.
    held = identify(kr270.with_deviations({"px2": 0.3}), m, fix=("px2",), outliers="off")  # a wrong model on purpose
    others = [n for n in result.names if n != "px2"]
    a = np.array([result.estimate[result.index(n)] for n in others])
    b = np.array([held.estimate[held.index(n)] for n in others])
    sd = np.array([held.std[held.index(n)] for n in others])
    assert np.max(np.abs(a - b) / sd) < 1e-6
    assert result.dof == held.dof
    assert result.cost == pytest.approx(held.cost, rel=1e-9)
    assert any("px2 ends on its upper bound 0.3" in w for w in result.warnings)


def test_a_missing_qp_backend_is_a_user_error_listing_the_installed_ones(outside_bound_data, kr270):
    m, _ = outside_bound_data
    with pytest.raises(UserError, match=r"--qp-solver 'no-such-solver' is not available; installed qpsolvers "
                                        r"backends: .*clarabel.*pip install qpsolvers\[no-such-solver\]"):
        identify(kr270, m, bounds={"px2": (-0.3, 0.3)}, qp_solver="no-such-solver")


def test_two_step_reaches_the_joint_optimum(two_station_data, kr270):
    m, _ = two_station_data
    joint = identify(kr270, m)
    two = identify(kr270, m, method="two-step")
    assert joint.converged and two.converged
    assert abs(two.cost - joint.cost) <= 1e-8 * joint.cost
    assert np.max(np.abs(two.estimate - joint.estimate) / joint.std) < 1e-3
    assert two.step_iterations[0] > 0 and two.step_iterations[1] > 0
    print(f"\njoint: {joint.iterations} iterations; two-step: {two.iterations} iterations "
          f"(step 1: {two.step_iterations[0]}, step 2: {two.step_iterations[1]})")
    assert two.iterations <= joint.iterations + 3   # variable projection: no slower than joint


def test_two_step_with_an_active_bound_reaches_the_joint_optimum(outside_bound_data, kr270):
    m, _ = outside_bound_data
    joint = identify(kr270, m, bounds={"px2": (-0.3, 0.3)})
    two = identify(kr270, m, bounds={"px2": (-0.3, 0.3)}, method="two-step")
    assert two.converged and two.at_bound == {"px2"}
    assert abs(two.cost - joint.cost) <= 1e-8 * joint.cost


def test_fixed_parameters_stay_nominal_and_leave_the_unknowns(kr270):
    rng = np.random.default_rng(23)
    dev = np.array([rng.normal(0, 0.5 if u == "mm" else 0.03) for u in kr270.parameter_units])
    dev[[kr270.parameter_index("px1"), kr270.parameter_index("dq5")]] = 0.0
    m, truth = simulate_measurements(kr270, rng, n_configs=25, deviations=dev)
    result = identify(kr270, m, fix=("px1", "dq5"))
    assert result.deviations["px1"] == 0.0 and result.deviations["dq5"] == 0.0
    assert "px1" not in result.names and "dq5" not in result.names
    assert len(result.deviations) == 18 and result.unknowns.size == 16 + 6 + 9
    z = truth.x_error(result) / result.std
    assert np.max(np.abs(z)) < max_abs_z(z.size, result.dof)      # family-wise 1e-3


def test_known_base_and_tool(kr270):
    rng = np.random.default_rng(24)
    m, truth = simulate_measurements(kr270, rng, n_configs=25, base_known=True, tool_known=True)
    result = identify(kr270, m, known=("base", "tool"))
    assert result.names == kr270.parameter_names
    np.testing.assert_array_equal(result.tool_points, kr270.tool_points)
    R, t = result.station_poses["S1"]
    np.testing.assert_array_equal(R, np.eye(3))
    np.testing.assert_array_equal(t, np.zeros(3))
    z = truth.x_error(result) / result.std
    assert np.max(np.abs(z)) < max_abs_z(z.size, result.dof)      # family-wise 1e-3


def test_planar2r_with_its_known_base_and_tool():
    robot = model.load_robot("planar2r")
    m, truth = simulate_measurements(robot, np.random.default_rng(25), n_configs=10, base_known=True,
                                     tool_known=True, deviation_std=(0.5, 0.0), sigma=0.01)
    result = identify(robot, m)
    assert result.names == ("px1", "px2")
    assert result.dof == 30 - 2
    assert np.max(np.abs(truth.x_error(result) / result.std)) < max_abs_z(2, result.dof)


def test_identified_robot_reproduces_the_fit(two_station_data, kr270):
    m, _ = two_station_data
    result = identify(kr270, m)
    robot = result.identified_robot()
    p = robot.positions(m.q)[m.config, m.point - 1]
    R = np.stack([result.station_poses[s][0] for s in m.station_ids])[m.station]
    t = np.stack([result.station_poses[s][1] for s in m.station_ids])[m.station]
    e = m.xyz - t - np.einsum("rab,rb->ra", R, p)
    np.testing.assert_allclose(e, result.residuals["after"].residuals, atol=1e-9)
    np.testing.assert_allclose(robot.tcp, result.tool_points.mean(axis=0), atol=1e-9)  # TCP = centroid


def test_too_few_configurations_name_what_cannot_be_identified(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(26), n_configs=3)
    with pytest.raises(IdentifiabilityError, match=r"cannot identify .*combination\(s\) leave every "
                                                   r"measurement unchanged.*--fix / --known") as info:
        identify(kr270, m)
    assert len(info.value.names) > 0
    assert set(info.value.names) <= set(Unknowns.build(kr270, station_ids=m.station_ids).names)


def test_a_last_joint_that_never_moves_cannot_be_told_from_the_tool(kr270):
    rng = np.random.default_rng(27)
    q = feasible_configurations(kr270, 30, rng)
    q[:, 5] = 30.0  # q6 constant: the last link and the tool points are one rigid body
    m, _ = simulate_measurements(kr270, rng, q=q)
    with pytest.raises(IdentifiabilityError, match=r"4 combination\(s\) leave every measurement unchanged") as info:
        identify(kr270, m)
    # Four robot parameters (py4 along axis 6, dq5, pz5, phiz5 of the last link) mix with the tool points.
    assert set(info.value.names) == {"py4", "dq5", "pz5", "phiz5"} | {f"t{j}.{c}" for j in (1, 2, 3)
                                                                      for c in "xyz"}


def test_a_tool_point_never_measured_is_named(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(28), n_configs=20)
    keep = m.point != 3
    m3 = type(m)(m.config_ids, m.q, m.station_ids, m.config[keep], m.point[keep], m.station[keep],
                 m.xyz[keep], "<no P3>")
    with pytest.raises(IdentifiabilityError, match=r"^<no P3> cannot identify t3.x, t3.y, t3.z: t3.x, t3.y, "
                                                   r"t3.z are not constrained by any measurement"):
        identify(kr270, m3)


def test_a_station_with_collinear_points_is_named(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(29), n_configs=20, n_stations=2)
    keep = (m.station == 0) | ((m.config == m.config[m.station == 1][0]) & (m.point < 3))
    m2 = type(m)(m.config_ids, m.q, m.station_ids, m.config[keep], m.point[keep], m.station[keep],
                 m.xyz[keep], "<few>")
    with pytest.raises(IdentifiabilityError, match=r"station S2 has 2 measured point\(s\)"):
        identify(kr270, m2)


def test_bad_arguments_are_user_errors(two_station_data, kr270):
    m, _ = two_station_data
    with pytest.raises(UserError, match=r"--method 'gauss'"):
        identify(kr270, m, method="gauss")
    with pytest.raises(UserError, match=r"unknown parameter 'px9'"):
        identify(kr270, m, fix=("px9",))
    with pytest.raises(UserError, match=r"bounds on px1: \[1, -1\]"):
        identify(kr270, m, bounds={"px1": (1.0, -1.0)})
    with pytest.raises(UserError, match=r"radial std A > 0"):
        identify(kr270, m, tracker_noise=(0.0, 0.01, 1.0))


@pytest.mark.parametrize("angle_deg", [30.0, 90.0])
def test_levenberg_marquardt_reaches_the_optimum_from_a_station_far_off(kr270, angle_deg):
    """Start the iteration with the station turned by up to 90 deg and 0.5 m off: the same optimum."""
    from identify.least_squares import solve_joint
    from model.rotations import rotation_from_vector

    m, _ = simulate_measurements(kr270, np.random.default_rng(60), n_configs=20)
    ref = identify(kr270, m)
    st = ref.state
    start = st.replace(station_rotations=rotation_from_vector(np.radians([angle_deg, 0, 0])) @ st.station_rotations,
                       station_translations=st.station_translations + 300.0, deviations=np.zeros(18))
    est, report, _, _ = solve_joint(ref.problem, start)
    assert report.converged
    assert report.cost == pytest.approx(ref.cost, rel=1e-9)
    np.testing.assert_allclose(ref.problem.difference(est, ref.state) / ref.std, 0.0, atol=1e-4)


def test_without_before_and_residual_analysis_the_same_optimum(two_station_data, kr270):
    # The "before" fit only supplies a starting point and Table 9's first column; the optimum of
    # eq. (13) does not depend on where the iteration starts (unique minimum near the truth).
    m, _ = two_station_data
    full = identify(kr270, m)
    lean = identify(kr270, m, before=False, residual_analysis=False)
    assert lean.converged and lean.residuals == {} and lean.before_iterations == 0
    assert full.before_iterations > 0 and set(full.residuals) == {"before", "after"}
    assert np.max(np.abs(lean.estimate - full.estimate) / full.std) < 1e-4
    np.testing.assert_allclose(lean.covariance, full.covariance, rtol=1e-6, atol=1e-14)
    assert lean.cost == pytest.approx(full.cost, rel=1e-9)
    only_before = identify(kr270, m, residual_analysis=False)
    assert only_before.residuals == {} and only_before.before_iterations == full.before_iterations


def test_known_base_with_unregistered_data_warns_and_registered_noisy_data_do_not(kr270):
    # Data from a tracker metres away, identified as if they were in the robot base frame: the
    # fit is absurd (sigma of metres) while a free station fits the nominal robot to about the
    # deviations' effect (mm). Registered data with 2 mm noise also give sigma > 1 mm, yet a free
    # station explains them no better: no registration warning there.
    m, _ = simulate_measurements(kr270, np.random.default_rng(30), n_configs=18, sigma=0.01)
    with pytest.raises(ImplausibleError, match="remove --known base"):
        identify(kr270, m, known=("base",))
    result = identify(kr270, m, known=("base",), accept_implausible=True)
    assert result.sigma > 100.0 and not result.plausibility.plausible
    warn = [w for w in result.warnings if "registered" in w and "IMPLAUSIBLE" not in w]
    assert len(warn) == 1 and "remove --known base" in warn[0] and "\n" not in warn[0]
    assert result.warnings[1] == warn[0]
    registered, _ = simulate_measurements(kr270, np.random.default_rng(31), n_configs=30, sigma=2.0,
                                          base_known=True)
    noisy = identify(kr270, registered, known=("base",))
    assert noisy.sigma > 1.0
    assert not any("registered" in w for w in noisy.warnings)
    assert not any("registered" in w for w in identify(kr270, m).warnings)
