"""Residual analysis before and after, per configuration and per point, and held-out validation."""

import numpy as np
import pytest

import model
from identify import identify
from identify.residuals import analyse_residuals, summarize
from identify.validation import validation_residuals
from model.errors import DataFileError
from test_identify_support import feasible_configurations, simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def test_coordinate_and_distance_statistics_follow_spec():
    e = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -12.0]])
    s = summarize(e)
    assert s.coordinate_max == 12.0
    assert s.coordinate_rms == pytest.approx(np.sqrt(169.0 / 6.0))
    assert s.distance_max == 12.0
    assert s.distance_rms == pytest.approx(np.sqrt(169.0 / 2.0))
    assert s.as_dict() == {"coordinate": {"max": 12.0, "rms": s.coordinate_rms},
                           "distance": {"max": 12.0, "rms": s.distance_rms}}


def test_per_configuration_and_per_point_summaries(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(40), n_configs=7, missing=0.3)
    e = np.random.default_rng(41).normal(size=(m.n_rows, 3))
    a = analyse_residuals(e, m)
    assert a.overall == summarize(e)
    listed = dict(a.per_configuration)
    for c, cid in enumerate(m.config_ids):
        rows = m.config == c
        if rows.any():
            ref = summarize(e[rows])
            got = listed[cid]
            np.testing.assert_allclose([got.coordinate_max, got.coordinate_rms, got.distance_max, got.distance_rms],
                                       [ref.coordinate_max, ref.coordinate_rms, ref.distance_max, ref.distance_rms])
            assert got.n_points == rows.sum()
    for j, s in a.per_point:
        assert s == summarize(e[m.point == j])
    d = a.as_dict()
    assert len(d["per_configuration"]) == len(listed) and len(d["per_point"]) == 3


def test_before_is_the_nominal_robot_with_best_fit_stations_and_tool(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(42), n_configs=20, n_stations=2)
    result = identify(kr270, m)
    nominal = identify(kr270, m, fix=kr270.parameter_names, outliers="off")  # the nominal model misfits
    np.testing.assert_allclose(result.residuals["before"].residuals, nominal.residuals["after"].residuals,
                               atol=1e-8)
    before, after = result.residuals["before"].overall, result.residuals["after"].overall
    assert before.distance_rms > 10 * after.distance_rms
    assert after.coordinate_rms == pytest.approx(np.sqrt(result.cost / (3 * m.n_rows)))


def test_held_out_measurements_show_how_the_calibration_generalises(kr270):
    rng = np.random.default_rng(43)
    q = feasible_configurations(kr270, 60, rng)
    m_all, truth = simulate_measurements(kr270, rng, q=q, sigma=0.05, n_stations=1)
    fit_rows = m_all.config < 30
    take = lambda rows, cfg: type(m_all)(tuple(m_all.config_ids[c] for c in cfg), m_all.q[cfg],
                                         m_all.station_ids, np.searchsorted(cfg, m_all.config[rows]),
                                         m_all.point[rows], m_all.station[rows], m_all.xyz[rows], "<held out>")
    m_fit = take(fit_rows, np.arange(30))
    m_out = take(~fit_rows, np.arange(30, 60))
    result = identify(kr270, m_fit)
    v = validation_residuals(result, m_out)
    assert v.overall.n_points == m_out.n_rows
    # Held-out residuals are noise plus the calibration's prediction error.  Linearised at the
    # estimate, e_out = eps_out - H_out (H_fit^T H_fit)^-1 H_fit^T eps_fit, so with the true
    # sigma its covariance is S = sigma^2 (I + H_out (H_fit^T H_fit)^-1 H_out^T) and
    # e_out^T S^-1 e_out ~ chi2(270).  Two-sided at 1e-3 (quantiles 5e-4 / 1 - 5e-4): a correct
    # implementation fails with probability 1e-3.  Catches held-out residuals computed with the
    # nominal robot or nominal tool points, another station pose, or sigma-scaled statistics.
    from scipy.stats import chi2
    from identify.problem import IdentificationProblem

    _, H = IdentificationProblem(kr270, m_all, result.unknowns).linearize(result.state)
    H = H.reshape(m_all.n_rows, 3, -1)
    H_fit, H_out = H[fit_rows].reshape(-1, H.shape[-1]), H[~fit_rows].reshape(-1, H.shape[-1])
    S = 0.05 ** 2 * (np.eye(H_out.shape[0]) + H_out @ np.linalg.solve(H_fit.T @ H_fit, H_out.T))
    e_out = v.residuals.reshape(-1)
    statistic = float(e_out @ np.linalg.solve(S, e_out))
    n = e_out.size
    assert chi2.ppf(5e-4, n) < statistic < chi2.ppf(1 - 5e-4, n), (statistic, n)


def test_held_out_data_from_an_unknown_station_is_an_error(kr270):
    m, _ = simulate_measurements(kr270, np.random.default_rng(44), n_configs=20)
    result = identify(kr270, m)
    other = type(m)(m.config_ids, m.q, ("T9",), m.config, m.point, m.station, m.xyz, "hold.csv")
    with pytest.raises(DataFileError, match=r"^hold.csv: station\(s\) T9 were not identified"):
        validation_residuals(result, other)
