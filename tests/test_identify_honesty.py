"""Is the reported uncertainty honest? Normalised errors over many simulated campaigns.

For every unknown z = (estimate - truth) / std.  30 configurations x 3 points give
dof = 90 * 3 - 33 = 237 residual degrees of freedom; with the a-posteriori scale each z is
Student's t(237) (variance 237/235), and the Mahalanobis distance of the whole error vector
with the reported covariance, divided by the number of unknowns k, is F(k, 237) (linearised
model, Gaussian noise).  Thresholds come from these laws for S = 200 seeds (see
``_assert_honest``); each test function checks 68 quantities with a family-wise false-failure
rate of 1e-3 (Bonferroni: two-sided 1.47e-5 each).
"""

import numpy as np
import pytest
from scipy import stats

import model
from identify import identify
from test_identify_support import simulate_measurements

FAMILY_ALPHA = 1e-3


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _campaigns(robot, seeds, **kwargs):
    Z, E, chi2, D, names = [], [], [], [], None
    for seed in seeds:
        rng = np.random.default_rng(seed)
        m, truth = simulate_measurements(robot, rng, n_configs=30, deviation_std=(0.5, 0.03), **kwargs)
        fit_kwargs = {"tracker_noise": kwargs["tracker_noise"]} if "tracker_noise" in kwargs else {}
        result = identify(robot, m, **fit_kwargs)
        assert result.converged
        err = truth.x_error(result)
        Z.append(err / result.std)
        E.append(err)
        chi2.append(result.chi2_dof)
        n_par = len(robot.parameter_names)
        p = slice(0, n_par)
        D.append((err @ np.linalg.solve(result.covariance, err),
                  err[p] @ np.linalg.solve(result.covariance[p, p], err[p])))
        names = result.names
        dof = result.dof
    return np.array(Z), np.array(E), np.array(chi2), np.array(D), names, dof


def _assert_honest(Z, D, n_par, dof):
    """Family-wise (1e-3 over 2 k + 2 checks) tests that z ~ t(dof) per unknown and that the
    Mahalanobis distances follow F(k, dof) (all unknowns) and F(n_par, dof) (robot parameters).

    Catches: a covariance not scaled by the residual variance or scaled with the wrong degrees
    of freedom by 10 % or more (pooled F means), dropped correlations (Mahalanobis), a biased
    unknown (mean z off by 0.31, i.e. 0.31 std), one unknown's std off by 25 %.
    """
    S, k = Z.shape
    n_checks = 2 * k + 2
    z_crit = stats.norm.ppf(1 - FAMILY_ALPHA / (2 * n_checks))
    var_t = dof / (dof - 2)
    mean, var = Z.mean(axis=0), Z.var(axis=0, ddof=1)
    lo, hi = stats.chi2.ppf([FAMILY_ALPHA / (2 * n_checks), 1 - FAMILY_ALPHA / (2 * n_checks)], S - 1)
    report = {"max |mean z|": round(float(np.abs(mean).max()), 3),
              "std z range": (round(float(np.sqrt(var.min())), 3), round(float(np.sqrt(var.max())), 3))}
    assert np.all(np.abs(mean) < z_crit * np.sqrt(var_t / S)), report
    assert np.all((var > var_t * lo / (S - 1)) & (var < var_t * hi / (S - 1))), report
    for d, m in ((D[:, 0], k), (D[:, 1], n_par)):
        f_mean, f_var = stats.f.stats(m, dof, moments="mv")
        assert abs(np.mean(d / m) - f_mean) < z_crit * np.sqrt(f_var / S), (m, np.mean(d / m), f_mean)


def test_normalised_errors_over_200_seeds_are_standard(kr270):
    """kr270, 30 random feasible configurations, 3 points, sigma 0.05 mm, a station 2.5-5 m away, rotated."""
    Z, _, _, D, names, dof = _campaigns(kr270, range(1000, 1200), sigma=0.05)
    n_par = len(kr270.parameter_names)
    print(f"\nmax |mean z| {np.abs(Z.mean(axis=0)).max():.3f}, std(z) in [{Z.std(axis=0, ddof=1).min():.3f}, "
          f"{Z.std(axis=0, ddof=1).max():.3f}], Mahalanobis / k: all {np.mean(D[:, 0]) / len(names):.3f}, "
          f"parameters {np.mean(D[:, 1]) / n_par:.3f} (F mean {dof / (dof - 2):.4f})")
    _assert_honest(Z, D, n_par, dof)


def test_tracker_noise_weights_are_honest_and_pay_off(kr270):
    """Radial std 0.15 mm, transverse 0.01 mm + 5 um/m: weighted fits are honest, and better than unweighted."""
    noise = (0.15, 0.01, 5.0)
    seeds = range(2000, 2200)
    Z, E_weighted, chi2, D, names, dof = _campaigns(kr270, seeds, tracker_noise=noise)
    n_par = len(kr270.parameter_names)
    print(f"\nweighted: max |mean z| {np.abs(Z.mean(axis=0)).max():.3f}, Mahalanobis / k "
          f"{np.mean(D[:, 0]) / len(names):.3f}, mean chi2/dof {chi2.mean():.3f}")
    _assert_honest(Z, D, n_par, dof)
    # The stated noise model fits: chi2/dof ~ chi2(dof) / dof, mean 1, std sqrt(2 / dof) per
    # seed; the mean of 200 within 3.29 std (false failure 1e-3).  Catches weights from the
    # wrong covariance (transverse and radial swapped gives chi2/dof far from 1).
    assert abs(chi2.mean() - 1.0) < 3.29 * np.sqrt(2 / dof / len(seeds))
    # Same data, isotropic weights: larger errors of the robot parameters.
    E_iso = []
    for seed in list(seeds)[:40]:
        rng = np.random.default_rng(seed)
        m, truth = simulate_measurements(kr270, rng, n_configs=30, deviation_std=(0.5, 0.03),
                                         tracker_noise=noise)
        # isotropic weights on radial-dominated noise: a wrong weight model on purpose, so no outlier test
        E_iso.append(truth.x_error(identify(kr270, m, outliers="off"))[:n_par])
    ratio = np.mean(np.array(E_iso) ** 2, axis=0) / np.mean(E_weighted[:40, :n_par] ** 2, axis=0)
    print(f"mean squared error, isotropic / weighted: median {np.median(ratio):.2f}")
    assert np.median(ratio) > 1.5
