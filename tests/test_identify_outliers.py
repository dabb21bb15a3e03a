"""Gross errors: the left-out test's null distribution, exact exclusion of injected errors, modes, cap, CLI.

The heavy versions (100 seeds per scenario, 1000 clean data sets, 10,000 x 3
points) are in benchmarks/outliers.py; these are small, statistically derived
versions of them.
"""

import dataclasses
import json

import numpy as np
import pytest

import model
from identify import identify, measurements_to_csv
from identify.__main__ import main
from identify.outliers import block_statistics, outlier_test, parse_exclusions
from model.errors import OutlierError, UserError
from test_identify_support import simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _shift(m, rows, offsets):
    xyz = m.xyz.copy()
    xyz[rows] += offsets
    return dataclasses.replace(m, xyz=xyz)


def test_left_out_statistics_follow_their_F_distribution_on_the_linearised_model(kr270):
    """Under the null, T/k ~ F(k, nu - k_A) exactly for a linear model: check the p-values' tails.

    kr270, 20 configs x 3 points, 2 stations, 10 % missing; 100 Gaussian noise draws,
    residuals r = (I - P) e of the linearised model. Per draw, the fraction of points
    (and of configs) with p-value below 0.1 and below 0.01; over the independent draws
    their mean must match 0.1 and 0.01 within z = 3.66 (two-sided 2.5e-4; four checks:
    family-wise false failure 1e-3) standard errors estimated from the draws themselves.
    Bugs it catches (tried): leverage ignored (the 0.1 tail falls to 0.04, 20 standard
    errors off), the scale of the fit with the point instead of without it (5 standard
    errors off); and the prediction
    covariance sign (I - P for a left-out row), the wrong degrees of freedom.
    """
    from scipy.special import fdtrc

    rng = np.random.default_rng(3)
    m, _ = simulate_measurements(kr270, rng, n_configs=20, sigma=0.0, n_stations=2, missing=0.1)
    fit = identify(kr270, m, outliers="off", before=False, residual_analysis=False)
    _, H = fit.problem.linearize(fit.state)
    n = m.n_rows
    fitted = np.ones(n, dtype=bool)
    fitted[:4] = False          # four rows left out of the fit: tested as predictions
    W = np.repeat(fitted, 3)
    free = np.ones(H.shape[1], dtype=bool)
    tails = {"point": [], "config": []}
    for _ in range(100):
        e = rng.normal(size=H.shape[0])
        x = np.linalg.lstsq(H[W], e[W], rcond=None)[0]
        r = e - H @ x
        # alpha tiny: no point is flagged, so every config block holds all its points
        test = outlier_test(fit.problem, r, H, free, fitted, np.ones(n, dtype=bool), 1e-12)
        nu = test.dof
        p_point = fdtrc(3, nu - 3 * fitted, test.point_statistic / 3)
        tested = np.isfinite(test.config_statistic)
        counts = np.bincount(m.config, minlength=m.n_configs)[tested]
        k_in = np.bincount(m.config[fitted], minlength=m.n_configs)[tested]
        p_config = fdtrc(3 * counts, nu - 3 * k_in, test.config_statistic[tested] / (3 * counts))
        tails["point"].append([np.mean(p_point < 0.1), np.mean(p_point < 0.01)])
        tails["config"].append([np.mean(p_config < 0.1), np.mean(p_config < 0.01)])
    for kind, values in tails.items():
        values = np.array(values)
        mean = values.mean(axis=0)
        se = values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])
        for level, mu, s in zip((0.1, 0.01), mean, se):
            assert abs(mu - level) < 3.66 * s, (kind, level, mu, s)


def test_block_statistics_of_a_single_row_are_the_closed_form():
    """One 3-row block in the fit: d = e^T (I - P)^-1 e; out of the fit: d = e^T (I + P)^-1 e."""
    rng = np.random.default_rng(4)
    H = rng.normal(size=(12, 4))
    e = rng.normal(size=12)
    inlier = np.ones(12, dtype=bool)
    inlier[9:] = False
    N = H[inlier].T @ H[inlier]
    w, V = np.linalg.eigh(N)
    G = H @ V @ np.diag(w ** -0.5) @ V.T
    d, dof, dof_in, rss_in = block_statistics(e, G, inlier, np.repeat(np.arange(4), 3), np.tile(np.arange(3), 4),
                                              4, 3)
    P = H @ np.linalg.solve(N, H.T)
    for b in range(4):
        s = slice(3 * b, 3 * b + 3)
        sign = -1.0 if b < 3 else 1.0
        expect = e[s] @ np.linalg.solve(np.eye(3) + sign * P[s, s], e[s])
        assert d[b] == pytest.approx(expect, rel=1e-10)
        assert dof[b] == 3 and dof_in[b] == (3 if b < 3 else 0)


def test_injected_gross_errors_are_excluded_exactly(kr270):
    """One point +3 mm; two points +5 mm; one config +2 mm: 3 seeds each, 20 x 3 points, sigma 0.05 mm.

    A 3 mm error is ~60 sigma: missing one has negligible probability. A clean
    row is excluded in a seed with probability <= alpha = 0.01, so 3 or more of
    the 9 seeds with an extra exclusion has probability 8e-5 (the tolerance).
    After exclusion the estimate is the ordinary fit without the injected rows
    (a robust estimate left in place, or a fit that kept them, would differ).
    """
    extra_seeds = 0
    for scenario in ("point", "two percent", "config"):
        for seed in range(3):
            rng = np.random.default_rng(700 + seed)
            m, _ = simulate_measurements(kr270, rng, n_configs=20, sigma=0.05)
            if scenario == "point":
                rows = np.zeros(m.n_rows, dtype=bool)
                rows[rng.integers(m.n_rows)] = True
                bad = _shift(m, rows, 3.0 * _unit(rng, 1))
            elif scenario == "two percent":
                rows = np.zeros(m.n_rows, dtype=bool)
                rows[rng.choice(m.n_rows, size=2, replace=False)] = True
                bad = _shift(m, rows, 5.0 * _unit(rng, 2))
            else:
                rows = m.config == rng.integers(m.n_configs)
                bad = _shift(m, rows, 2.0 * _unit(rng, 1))
            result = identify(kr270, bad)
            excluded = result.outlier_search.outlier_rows
            assert np.all(excluded[rows]), (scenario, seed)
            extra_seeds += bool(np.any(excluded & ~rows))
            if not np.any(excluded & ~rows):
                reference = identify(kr270, bad.select(~rows), outliers="off")
                assert np.max(np.abs(result.estimate - reference.estimate) / reference.std) < 1e-3
                assert result.dof == reference.dof and result.converged
            assert {o["config"] for o in result.outliers} == {m.config_ids[c] for c in m.config[excluded]}
    assert extra_seeds <= 2


def test_stations_missing_points_bounds_and_tracker_noise_keep_working(kr270):
    """Two stations, 15 % missing, a bound on px2, tracker noise weights: the one 3 mm error, and only it, goes."""
    noise = (0.03, 0.01, 2.0)
    rng = np.random.default_rng(41)
    m, truth = simulate_measurements(kr270, rng, n_configs=30, n_stations=2, missing=0.15, tracker_noise=noise)
    px2 = truth.deviations[kr270.parameter_index("px2")]
    bounds = {"px2": (px2 - 1.0, px2)}     # the truth on the bound: the estimate ends there about half the time
    rows = np.zeros(m.n_rows, dtype=bool)
    rows[np.flatnonzero(m.station == 1)[3]] = True
    bad = _shift(m, rows, [[0.0, 3.0, 0.0]])
    result = identify(kr270, bad, tracker_noise=noise, bounds=bounds)
    assert np.array_equal(result.outlier_search.outlier_rows, rows)
    assert result.outliers[0]["station"] == "S2" and result.outliers[0]["residual_mm"] == pytest.approx(3.0, abs=0.3)
    reference = identify(kr270, bad.select(~rows), outliers="off", tracker_noise=noise, bounds=bounds)
    assert np.allclose(result.estimate, reference.estimate, atol=1e-6)
    assert result.at_bound == reference.at_bound


def test_exact_data_with_one_gross_error(kr270):
    """Noise-free data: residuals are numerically zero, the one error is found and nothing else."""
    rng = np.random.default_rng(42)
    m, truth = simulate_measurements(kr270, rng, n_configs=15, sigma=0.0)
    assert identify(kr270, m).outliers == []
    rows = np.zeros(m.n_rows, dtype=bool)
    rows[7] = True
    result = identify(kr270, _shift(m, rows, [[0.0, 0.0, 1.0]]))
    assert np.array_equal(result.outlier_search.outlier_rows, rows)
    assert np.max(np.abs(truth.x_error(result))) < 1e-6


def test_detect_off_exclude_and_the_cap(kr270):
    rng = np.random.default_rng(43)
    m, _ = simulate_measurements(kr270, rng, n_configs=30, sigma=0.05)
    rows = np.zeros(m.n_rows, dtype=bool)
    rows[[5, 40]] = True
    bad = _shift(m, rows, 4.0 * _unit(rng, 2))
    plain = identify(kr270, bad, outliers="off")
    assert plain.outliers == [] and plain.outlier_search is None
    detected = identify(kr270, bad, outliers="detect")
    assert np.array_equal(detected.estimate, plain.estimate)
    assert [o["excluded"] for o in detected.outliers] == [False, False]
    assert "kept in the fit" in detected.warnings[0]
    # --exclude: the user's rows are left out, listed, and the rest is still searched
    user = identify(kr270, bad, exclude=f"{m.config_ids[m.config[5]]}:{m.point[5]}")
    assert [(o["level"], o["excluded"]) for o in user.outliers] == [("user", True), ("point", True)]
    assert user.outliers[0]["statistic"] > user.outliers[0]["threshold"]
    # 10 % of the points shifted: more than 5 % and more than one config
    many = rng.choice(m.n_rows, size=9, replace=False)
    worse = _shift(m, many, 5.0 * _unit(rng, 9))
    with pytest.raises(OutlierError, match=r"of 90 points .* more than 5 %"):
        identify(kr270, worse)
    assert any("more than 5 %" in w for w in identify(kr270, worse, outliers="detect").warnings)


def test_exclusion_syntax():
    assert parse_exclusions("c1, c7:2,") == (("c1", None), ("c7", 2))
    assert parse_exclusions("a:b:3") == (("a:b", 3),)
    with pytest.raises(UserError, match="CONFIG:POINT"):
        parse_exclusions("c1:x")


def test_command_line_table_result_json_and_errors(tmp_path, capsys, kr270):
    rng = np.random.default_rng(44)
    m, _ = simulate_measurements(kr270, rng, n_configs=18, sigma=0.01)
    rows = np.zeros(m.n_rows, dtype=bool)
    rows[10] = True
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(_shift(m, rows, [[2.0, 0.0, 0.0]])))
    out_path = tmp_path / "result.json"
    assert main([str(path), "-o", str(out_path)]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out_path.read_text())
    (entry,) = doc["outliers"]
    assert {"config", "point", "station", "residual_mm", "statistic", "excluded"} <= set(entry)
    assert (entry["config"], entry["point"], entry["station"]) == (m.config_ids[m.config[10]], int(m.point[10]), "S1")
    assert entry["excluded"] and entry["residual_mm"] == pytest.approx(2.0, abs=0.1)
    table = out[out.index("Outliers"):]
    assert f"{entry['config']:<12} {entry['point']:>5} S1" in table and "excluded" in table
    assert "1 of 54 measured points excluded" in err
    assert doc["measurements"]["rows"] == 53
    for argv, message in ((["--exclude", "nope"], "no config 'nope'"), (["--outliers", "drop"], "invalid choice"),
                          (["--outlier-alpha", "2"], "--outlier-alpha 2.0: expected a probability")):
        try:
            status = main([str(path), "-o", str(tmp_path / "x.json"), *argv])
        except SystemExit as e:   # argparse's own errors
            status = e.code
        assert status == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
