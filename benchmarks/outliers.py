"""Gross-error detection on simulated kr270 data: power, exactness, false alarms, speed (issue 13).

Prints, for 100 seeds each (``--seeds``), how often exactly the injected rows
are excluded and how far the estimates after exclusion lie from the fit of the
same data without the gross errors (in its std), for: one point +3 mm; 2 % of
the points +5 mm in random directions; one whole config shifted 2 mm. Then the
fraction of clean data sets with any flag (``--clean-seeds``, default 1000, at
alpha 0.01) beside its binomial interval (false-failure rate 1e-3), for 18 x 3
and 50 x 3 points (two stations, 10 % missing, --tracker-noise), and at
10,000 x 3 points (``--large-seeds`` full fits, plus 500 draws of the linearised
model). Run: ``python benchmarks/outliers.py``.
"""

import argparse
import dataclasses
import os
import time

import numpy as np

from doe.simulate import simulate
from identify import identify
from model import load_robot
from model.errors import OutlierError

from identification import feasible_configurations  # the sibling benchmark script (same draws)


def random_directions(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def inject(measurements, rng, scenario):
    """(measurements with gross errors, bool mask of the injected rows)."""
    m = measurements
    xyz = m.xyz.copy()
    rows = np.zeros(m.n_rows, dtype=bool)
    if scenario == "one point +3 mm":
        k = rng.integers(m.n_rows)
        xyz[k] += 3.0 * random_directions(rng, 1)[0]
        rows[k] = True
    elif scenario == "2% points +5 mm":
        k = rng.choice(m.n_rows, size=max(1, int(round(0.02 * m.n_rows))), replace=False)
        xyz[k] += 5.0 * random_directions(rng, k.size)
        rows[k] = True
    elif scenario == "one config +2 mm":
        c = rng.integers(m.n_configs)
        rows = m.config == c
        xyz[rows] += 2.0 * random_directions(rng, 1)[0]
    return dataclasses.replace(m, xyz=xyz), rows


def binomial_interval(n, p, false_failure=1e-3):
    from scipy.stats import binom

    return int(binom.ppf(false_failure / 2, n, p)), int(binom.isf(false_failure / 2, n, p))


def injected(robot, seeds, n_configs, sigma):
    print(f"\nInjected gross errors: kr270, {n_configs} random configs x 3 points, sigma {sigma} mm, "
          f"{seeds} seeds each")
    for scenario in ("one point +3 mm", "2% points +5 mm", "one config +2 mm"):
        exact, worst, same, times, extra, missed, refused = 0, [], [], [], 0, 0, 0
        for seed in range(seeds):
            rng = np.random.default_rng(10_000 + seed)
            q = feasible_configurations(robot, n_configs, rng)
            m, _ = simulate(robot, q, rng=rng, sigma=sigma, deviation_std=(0.5, 0.03))
            bad, rows = inject(m, rng, scenario)
            t = time.perf_counter()
            try:
                result = identify(robot, bad)
            except OutlierError:          # more than the cap flagged: counted as not exact
                refused += 1
                continue
            times.append(time.perf_counter() - t)
            excluded = result.outlier_search.outlier_rows
            exact += bool(np.array_equal(excluded, rows))
            extra += int(np.sum(excluded & ~rows))
            missed += int(np.sum(rows & ~excluded))
            reference = identify(robot, bad.select(~rows), outliers="off")   # the fit without the outliers
            clean = identify(robot, m, outliers="off")                         # all rows before injection
            same.append(np.max(np.abs(result.estimate - reference.estimate) / reference.std))
            worst.append(np.max(np.abs(result.estimate - clean.estimate) / clean.std))
        worst, same = np.array(worst), np.array(same)
        print(f"  {scenario:<18}: exactly the injected rows excluded in {exact}/{seeds} "
              f"(rows missed {missed}, extra rows excluded {extra}; refused as over the cap: {refused})")
        print(f"  {'':<18}  max over unknowns |estimate - fit without the injected rows| / std: max "
              f"{same.max():.2g} (<= 1 in {np.sum(same <= 1)}/{seeds}); against the fit of the data before "
              f"injection (all rows): median {np.median(worst):.3f}, max {worst.max():.3f} "
              f"(<= 1 in {np.sum(worst <= 1)}/{seeds}); identify median {np.median(times):.3f} s")


def clean_rate(robot, seeds, n_configs, alpha, **kwargs):
    flagged, times = 0, []
    for seed in range(seeds):
        rng = np.random.default_rng(50_000 + seed)
        q = feasible_configurations(robot, n_configs, rng)
        m, _ = simulate(robot, q, rng=rng, deviation_std=(0.5, 0.03), **kwargs)
        options = {"tracker_noise": kwargs["tracker_noise"]} if "tracker_noise" in kwargs else {}
        t = time.perf_counter()
        result = identify(robot, m, outlier_alpha=alpha, **options)
        times.append(time.perf_counter() - t)
        flagged += bool(result.outliers)
    lo, hi = binomial_interval(seeds, alpha)
    inside = "inside" if lo <= flagged <= hi else "OUTSIDE"
    print(f"  {n_configs:>5} x 3 {str(kwargs):<62}: {flagged}/{seeds} data sets flagged "
          f"(rate {flagged / seeds:.4f}; binomial interval at 1e-3 [{lo}, {hi}]: {inside}); "
          f"identify median {np.median(times):.3f} s")


def linearised_rate(robot, n_configs, draws, alpha):
    """The test on the linearised model at 10,000 x 3: r = (I - P) e for Gaussian e, exact for a linear model."""
    from identify.outliers import outlier_test

    rng = np.random.default_rng(7)
    q = feasible_configurations(robot, n_configs, rng)
    m, _ = simulate(robot, q, rng=rng, sigma=0.0, deviation_std=(0.5, 0.03))
    fit = identify(robot, m, outliers="off", before=False, residual_analysis=False)
    problem = fit.problem
    _, H = problem.linearize(fit.state)
    Q, _ = np.linalg.qr(H)
    fitted = np.ones(m.n_rows, dtype=bool)
    free = np.ones(H.shape[1], dtype=bool)
    flagged = 0
    t = time.perf_counter()
    for _ in range(draws):
        e = rng.normal(0.0, 0.01, size=H.shape[0])
        r = e - Q @ (Q.T @ e)
        flagged += bool(outlier_test(problem, r, H, free, fitted, fitted, alpha).flagged_rows.any())
    lo, hi = binomial_interval(draws, alpha)
    inside = "inside" if lo <= flagged <= hi else "OUTSIDE"
    print(f"  {n_configs:>5} x 3 linearised model, {draws} noise draws: {flagged}/{draws} flagged "
          f"(binomial interval [{lo}, {hi}]: {inside}); one test {(time.perf_counter() - t) / draws:.3f} s")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--clean-seeds", type=int, default=1000)
    parser.add_argument("--large-seeds", type=int, default=20)
    parser.add_argument("--linearised-draws", type=int, default=500)
    parser.add_argument("--configs", type=int, default=50, help="configs of the injected-error data sets")
    args = parser.parse_args(argv)
    robot = load_robot("kr270")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    if args.seeds:
        injected(robot, args.seeds, args.configs, 0.05)
    alpha = 0.01
    print(f"\nClean data, alpha {alpha}: fraction of data sets with any point or config flagged")
    if args.clean_seeds:
        clean_rate(robot, args.clean_seeds, 18, alpha, sigma=0.05)
        clean_rate(robot, args.clean_seeds // 2, 50, alpha, tracker_noise=(0.05, 0.01, 5.0), stations=2,
                   missing=0.1)
    if args.large_seeds:
        clean_rate(robot, args.large_seeds, 10_000, alpha, sigma=0.05)
    if args.linearised_draws:
        linearised_rate(robot, 10_000, args.linearised_draws, alpha)


if __name__ == "__main__":
    main()
