"""--cv K: folds by pose, stratified by station; held-out residuals against their closed form and the truth."""

import dataclasses
import json

import numpy as np
import pytest

import model
from identify import identify, measurements_to_csv, parse_measurements
from identify.__main__ import main
from identify.cross_validation import (CrossValidationError, build_folds, cross_validate, pose_groups,
                                       predict)
from test_identify_support import feasible_configurations, simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _with_repeats(kr270, rng, n_poses, repeats, sigma=0.01, **kwargs):
    """Each pose measured ``repeats`` times, the joints of each repeat off by encoder noise (<= 0.003 deg)."""
    q = feasible_configurations(kr270, n_poses, rng)
    q = np.repeat(q, repeats, axis=0) + rng.uniform(-0.003, 0.003, size=(n_poses * repeats, kr270.n_joints))
    return simulate_measurements(kr270, rng, q=q, sigma=sigma, **kwargs)


def test_repeats_are_one_pose_and_share_a_fold_stratified_by_station(kr270):
    rng = np.random.default_rng(60)
    m, _ = _with_repeats(kr270, rng, 12, 2, n_stations=2)
    groups = pose_groups(m)
    assert np.array_equal(groups, np.repeat(np.arange(12), 2))
    folds = build_folds(m, 4)
    assert np.all(folds[0::2] == folds[1::2])                       # repeats together
    station_of_config = np.array([m.station[m.config == c][0] for c in range(m.n_configs)])
    for s in (0, 1):                                                   # each station spread over all folds
        counts = np.bincount(folds[station_of_config == s][0::2], minlength=4)
        assert counts.max() - counts.min() <= 1 and counts.min() >= 1
    # 0.02 deg apart is another pose; a pose column overrides the joints
    q = m.q.copy()
    q[1] = q[0] + 0.02
    assert pose_groups(dataclasses.replace(m, q=q))[1] != pose_groups(dataclasses.replace(m, q=q))[0]
    text = measurements_to_csv(dataclasses.replace(m, pose_ids=tuple(f"P{c // 3}" for c in range(m.n_configs))))
    assert text.splitlines()[0].endswith(",station,pose")
    parsed = parse_measurements(text, kr270)
    assert np.array_equal(pose_groups(parsed), np.arange(m.n_configs) // 3)
    with pytest.raises(CrossValidationError, match=r"--cv 13: .* only 12 distinct poses"):
        build_folds(m, 13)


def test_leave_one_pose_out_residuals_are_the_deleted_residuals(kr270):
    r"""K = number of poses: each held-out residual is :math:`(I - P_{cc})^{-1} e_c` of the full fit.

    Exact for a linear model; with 0.01 mm noise the model is linear to ~1e-4 relative over the
    step of one refit. Bug caught: a held-out prediction from the full fit (residual e_c, 1/(1 - h)
    smaller), stations or tool points not refitted, folds leaking rows.
    """
    from scipy.linalg import solve_triangular

    rng = np.random.default_rng(61)
    m, _ = simulate_measurements(kr270, rng, n_configs=10, sigma=0.01)
    fit = identify(kr270, m, outliers="off")
    cv = cross_validate(kr270, m, m.n_configs, fit.options.replace(outliers="off"))
    r, H = fit.problem.linearize(fit.state)
    N = H.T @ H
    D = np.sqrt(np.diag(N))
    L = np.linalg.cholesky(N / np.outer(D, D))
    G = solve_triangular(L, (H / D).T, lower=True).T
    e = r.reshape(-1, 3)
    for c in range(m.n_configs):
        rows = np.flatnonzero(m.config == c)
        obs = (3 * rows[:, None] + np.arange(3)).ravel()
        P = G[obs] @ G[obs].T
        deleted = np.linalg.solve(np.eye(obs.size) - P, e[rows].ravel())
        np.testing.assert_allclose(cv.residuals[rows].ravel(), deleted, rtol=2e-3, atol=2e-6)


def test_cv_estimates_the_error_of_new_measurements_at_new_poses(kr270):
    """4 seeds, 20 poses, K = 4: mean CV distance RMS within 20 % of new poses' (300 each, true robot + noise).

    benchmarks/cross_validation.py (50 seeds): ratio of means 1.056 / 1.021 at 18 / 30 poses,
    per-seed ratios within [0.82, 1.25] / [0.92, 1.14]. With a per-seed std below 0.1 the 4-seed
    mean has a standard error below 0.05: 0.2 off is more than 4 of them (false failure < 1e-4).
    Bug caught: CV on the training rows (ratio
    about sqrt(1 - h) / sqrt(1 + h) ~ 0.77 for the mean leverage h = 0.25 of 20 poses), residuals
    of the wrong rows.
    """
    ratios = []
    for seed in range(4):
        rng = np.random.default_rng(62 + seed)
        both, truth = simulate_measurements(kr270, rng, n_configs=320, sigma=0.05)
        calibration = both.config < 20
        m, new = both.select(calibration), both.select(~calibration)
        fit = identify(kr270, m)
        cv = cross_validate(kr270, m, 4, fit.options.replace(outliers="off"))
        e = new.xyz - predict(fit, new)
        ratios.append(cv.distance_rms / np.sqrt(np.mean(np.sum(e ** 2, axis=1))))
    assert abs(np.mean(ratios) - 1.0) < 0.2, ratios


def test_a_k_whose_training_folds_cannot_identify_is_a_user_error_naming_the_k_that_work(kr270):
    """6 poses: 2 folds train on 3 poses (kr270 needs 5); only leaving one pose out works."""
    rng = np.random.default_rng(63)
    m, _ = simulate_measurements(kr270, rng, n_configs=6, sigma=0.01)
    with pytest.raises(CrossValidationError, match=r"--cv 2: a training fold .* --cv 6 to 6 work"):
        cross_validate(kr270, m, 2)


def test_command_line_cv_in_result_json_and_on_stdout(tmp_path, capsys, kr270):
    rng = np.random.default_rng(64)
    m, _ = simulate_measurements(kr270, rng, n_configs=12, sigma=0.01, n_stations=2)
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(m))
    assert main([str(path), "-o", str(tmp_path / "r.json"), "--cv", "4"]) == 0
    out, _ = capsys.readouterr()
    cv = json.loads((tmp_path / "r.json").read_text())["residuals"]["cv"]
    assert cv["folds"] == 4 and 0 < cv["distance"]["rms"] <= cv["distance"]["max"]
    assert f"distance RMS {cv['distance']['rms']:.4f} mm" in out
    assert main([str(path), "-o", str(tmp_path / "x.json"), "--cv", "13"]) == 2
    assert "only 12 distinct poses" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
