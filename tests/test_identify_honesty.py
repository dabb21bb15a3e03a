"""Is the reported uncertainty honest? Normalised errors over many simulated campaigns.

z = (estimate - truth) / std for every unknown. With the a-posteriori scale the
z follow Student's t on ~237 dof (variance 1.008): their mean must be near 0,
their spread near 1 and the pooled mean of z^2 near 1. The tolerances leave a
correct estimator a small chance to fail (std of a 200-sample std ~0.05).
"""

import numpy as np
import pytest

import model
from identify import identify
from test_identify_support import simulate_measurements


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


def _campaigns(robot, seeds, **kwargs):
    Z, E, chi2, names = [], [], [], None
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
        names = result.names
    return np.array(Z), np.array(E), np.array(chi2), names


def test_normalised_errors_over_200_seeds_are_standard(kr270):
    """kr270, 30 random feasible configurations, 3 points, sigma 0.05 mm, a station 2.5-5 m away, rotated."""
    Z, _, _, names = _campaigns(kr270, range(1000, 1200), sigma=0.05)
    mean = Z.mean(axis=0)
    spread = Z.std(axis=0, ddof=1)
    report = {n: (round(a, 3), round(b, 3)) for n, a, b in zip(names, mean, spread)}
    n_par = kr270.parameter_names.__len__()
    pooled_parameters = float(np.mean(Z[:, :n_par] ** 2))
    pooled_all = float(np.mean(Z ** 2))
    print(f"\nrobot parameters: max |mean z| {np.abs(mean[:n_par]).max():.3f}, std(z) in "
          f"[{spread[:n_par].min():.3f}, {spread[:n_par].max():.3f}], pooled mean z^2 {pooled_parameters:.3f}; "
          f"all {len(names)} unknowns: pooled mean z^2 {pooled_all:.3f}")
    assert np.all(np.abs(mean) < 0.25), report
    assert np.all((spread > 0.83) & (spread < 1.17)), report
    assert 0.9 < pooled_parameters < 1.1
    assert 0.9 < pooled_all < 1.1


def test_tracker_noise_weights_are_honest_and_pay_off(kr270):
    """Radial std 0.15 mm, transverse 0.01 mm + 5 um/m: weighted fits are honest, and better than unweighted."""
    noise = (0.15, 0.01, 5.0)
    seeds = range(2000, 2200)
    Z, E_weighted, chi2, names = _campaigns(kr270, seeds, tracker_noise=noise)
    n_par = len(kr270.parameter_names)
    mean, spread = Z.mean(axis=0), Z.std(axis=0, ddof=1)
    print(f"\nweighted: max |mean z| {np.abs(mean).max():.3f}, std(z) in [{spread.min():.3f}, {spread.max():.3f}], "
          f"pooled mean z^2 {np.mean(Z ** 2):.3f}, mean chi2/dof {chi2.mean():.3f}")
    assert np.all(np.abs(mean) < 0.25)
    assert np.all((spread > 0.83) & (spread < 1.17))
    assert 0.9 < float(np.mean(Z[:, :n_par] ** 2)) < 1.1
    assert abs(chi2.mean() - 1.0) < 0.04          # the stated noise model fits: chi2/dof ~ 1
    # Same data, isotropic weights: larger errors of the robot parameters.
    E_iso = []
    for seed in list(seeds)[:40]:
        rng = np.random.default_rng(seed)
        m, truth = simulate_measurements(kr270, rng, n_configs=30, deviation_std=(0.5, 0.03),
                                         tracker_noise=noise)
        E_iso.append(truth.x_error(identify(kr270, m))[:n_par])
    ratio = np.mean(np.array(E_iso) ** 2, axis=0) / np.mean(E_weighted[:40, :n_par] ** 2, axis=0)
    print(f"mean squared error, isotropic / weighted: median {np.median(ratio):.2f}")
    assert np.median(ratio) > 1.5
