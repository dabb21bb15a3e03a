"""--cv against the truth it estimates: noisy measurements at new poses predicted by the calibrated model.

For each seed: kr270 data at N random poses (noise sigma, one station), the
identification, K-fold cross-validation by pose; then 300 new random poses
measured by the true robot with the same noise, predicted by the identified
model: their distance RMS is what --cv estimates (it includes the noise). Prints
the mean of both over the seeds, their ratio, and the time of one --cv.
Run: ``python benchmarks/cross_validation.py [--seeds 50] [--k 5]``.
"""

import argparse
import os
import time

import numpy as np

from doe.simulate import simulate
from identify import identify
from identify.cross_validation import cross_validate, predict
from model import load_robot

from identification import feasible_configurations  # the sibling benchmark script (same draws)


def one_seed(robot, seed, n_poses, k, sigma, n_new=300):
    rng = np.random.default_rng(90_000 + seed)
    q = feasible_configurations(robot, n_poses + n_new, rng)
    both, truth = simulate(robot, q, rng=rng, sigma=sigma, deviation_std=(0.5, 0.03))
    calibration = both.config < n_poses
    m, new = both.select(calibration), both.select(~calibration)
    result = identify(robot, m)
    t = time.perf_counter()
    cv = cross_validate(robot, m, k, result.options.replace(outliers="off"))
    elapsed = time.perf_counter() - t
    e = new.xyz - predict(result, new)
    return cv.distance_rms, float(np.sqrt(np.mean(np.einsum("ri,ri->r", e, e)))), elapsed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--sigma", type=float, default=0.05)
    args = parser.parse_args(argv)
    robot = load_robot("kr270")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    for n_poses in (18, 30, 60):
        rows = np.array([one_seed(robot, s, n_poses, args.k, args.sigma) for s in range(args.seeds)])
        cv, new, elapsed = rows.T
        ratio = cv.mean() / new.mean()
        print(f"{n_poses:>3} poses x 3 points, sigma {args.sigma} mm, --cv {args.k}, {args.seeds} seeds: "
              f"mean CV distance RMS {cv.mean():.4f} mm, mean new-pose distance RMS {new.mean():.4f} mm, "
              f"ratio {ratio:.3f} ({'within' if abs(ratio - 1) <= 0.2 else 'OUTSIDE'} 20 %); per-seed ratio "
              f"median {np.median(cv / new):.3f} [{np.min(cv / new):.3f}, {np.max(cv / new):.3f}]; "
              f"one --cv {np.median(elapsed):.3f} s")


if __name__ == "__main__":
    main()
