"""Covariance, std, Student-t intervals, warnings and the bootstrap, against closed forms."""

import numpy as np
import pytest
from scipy import stats

import model
from identify import identify
from test_identify_support import simulate_measurements


@pytest.fixture(scope="module")
def planar():
    return model.load_robot("planar2r")


def _planar_data(robot, q2, seed, sigma=0.02):
    rng = np.random.default_rng(seed)
    q = np.stack([rng.uniform(-180, 180, q2.size), q2], axis=1)
    return (q, *simulate_measurements(robot, rng, q=q, base_known=True, tool_known=True,
                                      deviation_std=(0.5, 0.0), sigma=sigma))


def test_linear_case_matches_ordinary_least_squares_exactly(planar):
    """planar2r with base and tool known: p = px1 (c1, s1) + px2 (c12, s12) is linear in (px1, px2)."""
    q, m, _ = _planar_data(planar, np.linspace(-150, 150, 12), seed=30)
    result = identify(planar, m)
    a1 = np.radians(q[:, 0])
    a12 = np.radians(q[:, 0] + q[:, 1])
    A = np.zeros((12, 3, 2))
    A[:, 0, 0], A[:, 1, 0] = np.cos(a1), np.sin(a1)
    A[:, 0, 1], A[:, 1, 1] = np.cos(a12), np.sin(a12)
    A = A[m.config].reshape(-1, 2)
    y = m.xyz.reshape(-1)
    theta, rss, *_ = np.linalg.lstsq(A, y, rcond=None)
    np.testing.assert_allclose(result.estimate, theta - [1000.0, 800.0], atol=1e-10)
    dof = 36 - 2
    s2 = float(rss[0]) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    assert result.dof == dof
    assert result.sigma == pytest.approx(np.sqrt(s2), rel=1e-9)
    assert result.chi2_dof == pytest.approx(s2, rel=1e-9)
    np.testing.assert_allclose(result.covariance, cov, rtol=1e-9)
    t = stats.t.ppf(0.975, dof)
    np.testing.assert_allclose(result.ci95[:, 1] - result.estimate, t * np.sqrt(np.diag(cov)), rtol=1e-9)
    np.testing.assert_allclose(result.estimate - result.ci95[:, 0], t * np.sqrt(np.diag(cov)), rtol=1e-9)


def test_nearly_parallel_links_warn_about_correlation_and_conditioning(planar):
    """q2 within +-2 deg: only px1 + px2 is well determined, px1 and px2 are strongly anti-correlated."""
    _, m, _ = _planar_data(planar, np.linspace(-2, 2, 12), seed=31)
    result = identify(planar, m, condition_warning=50.0)
    corr = result.covariance[0, 1] / (result.std[0] * result.std[1])
    assert corr < -0.95
    assert result.correlated == [("px1", "px2", pytest.approx(corr))]
    assert any("px1 and px2 are strongly correlated" in w for w in result.warnings)
    assert any("poorly conditioned" in w for w in result.warnings)
    well = identify(planar, _planar_data(planar, np.linspace(-150, 150, 12), seed=31)[1])
    assert well.correlated == [] and not any("poorly" in w for w in well.warnings)


def test_bootstrap_intervals_agree_with_the_covariance(tmp_path):
    robot = model.load_robot("kr270")
    m, _ = simulate_measurements(robot, np.random.default_rng(32), n_configs=20, sigma=0.05)
    result = identify(robot, m, sampling=300, rng=np.random.default_rng(33))
    s = result.sampling
    assert s.n_samples == 300 and s.n_failed == 0
    # 300 samples: s.std / std is a sample-std ratio (chi2(299)); the percentile half-width has a
    # relative std of sqrt(p (1 - p) / n) / phi(z) / z / sqrt(2) = 5.6 % (p = 0.975, n = 300) around
    # z / t(dof) = 0.992.  33 unknowns x 2 checks, family-wise 1e-3.  Catches a bootstrap that
    # draws noise with the wrong sigma, or intervals at another level.
    from statistics import NormalDist

    from thresholds import max_abs_z, std_ratio_interval
    k = 2 * result.std.size
    lo, hi = std_ratio_interval(300, k)
    ratio = s.std / result.std
    assert np.all((ratio > lo) & (ratio < hi)), np.round(ratio, 2)
    ratio_ci = s.half_width / (result.ci95[:, 1] - result.estimate)
    z95 = NormalDist().inv_cdf(0.975)
    rel = np.sqrt(0.975 * 0.025 / 300) / NormalDist().pdf(z95) / z95 / np.sqrt(2)
    centre = z95 / result.t95
    assert np.all(np.abs(ratio_ci - centre) < max_abs_z(k) * rel * centre), np.round(ratio_ci, 2)
    inside = (s.ci95[:, 0] < result.estimate) & (result.estimate < s.ci95[:, 1])
    assert inside.all()


def test_tracker_noise_sigma_is_the_isotropic_equivalent():
    robot = model.load_robot("kr270")
    noise = (0.05, 0.02, 0.0)
    m, _ = simulate_measurements(robot, np.random.default_rng(34), n_configs=60, tracker_noise=noise)
    result = identify(robot, m, tracker_noise=noise)
    # per-coordinate variance of the model: (A^2 + 2 B^2) / 3, scaled by chi2/dof
    expected = np.sqrt(result.chi2_dof * (0.05**2 + 2 * 0.02**2) / 3)
    assert result.sigma == pytest.approx(expected, rel=1e-9)
    # chi2/dof ~ chi2(dof) / dof for the right noise model: two-sided 1e-3.
    from thresholds import chi2_interval
    lo, hi = chi2_interval(result.dof)
    assert lo / result.dof < result.chi2_dof < hi / result.dof


def test_posterior_of_a_small_linear_fit_against_its_closed_form():
    # y = H x + e with 4 observations of 2 unknowns, the second held on a bound: written out
    # here, cov = s^2 (h1^T h1)^-1 on the free one with s^2 = cost / (4 - 1), zeros for the held
    # one, its correlation rows and columns zero (mutmut survivors: zero-variance rows of the
    # correlation matrix, the degrees of freedom at their smallest).
    from identify.uncertainty import correlation_matrix, posterior, student_t_quantile

    H = np.array([[1.0, 2.0], [2.0, -1.0], [0.5, 0.3], [1.5, 0.7]])
    u = posterior(H, 6.0, np.array([True, False]), ("a", "b"))
    assert u.dof == 3 and u.chi2_dof == pytest.approx(2.0, rel=1e-12)
    assert u.covariance[0, 0] == pytest.approx(2.0 / np.sum(H[:, 0] ** 2), rel=1e-12)
    assert u.covariance[1, 1] == 0.0 and u.covariance[0, 1] == 0.0 and u.std[1] == 0.0
    assert u.t95 == pytest.approx(student_t_quantile(3), rel=1e-12)
    assert u.half_width[0] == pytest.approx(u.t95 * u.std[0], rel=1e-12)
    R = correlation_matrix(np.array([[4.0, 0.0, 3.0], [0.0, 0.0, 0.0], [3.0, 0.0, 9.0]]))
    np.testing.assert_allclose(R, [[1.0, 0.0, 0.5], [0.0, 0.0, 0.0], [0.5, 0.0, 1.0]], atol=1e-15)
    # One residual degree of freedom is still one; none leaves the scale undetermined.
    one = posterior(H[:2], 0.5, np.array([True, False]), ("a", "b"))
    assert one.dof == 1 and one.chi2_dof == pytest.approx(0.5) and np.isfinite(one.t95)
    none = posterior(H[:2], 0.0, np.array([True, True]), ("a", "b"))
    assert none.dof == 0 and np.isnan(none.chi2_dof) and none.t95 == np.inf
