"""Timing of identification: 18 x 3 and 10,000 x 3 configurations x points, in-process and whole command.

Targets (issue 3): under 0.05 s (18 configurations) and under 3 s (10,000) in-process;
(issue 13) with outlier detection on 18 x 3 still under 0.05 s, printed beside the plain fit.
Run after installing: ``python benchmarks/identification.py [--repeats R]``. (Named unlike any
package: a script's folder comes first on ``sys.path``.)
"""

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from doe.simulate import simulate
from identify import identify, measurements_to_csv
from model import load_robot


def feasible_configurations(robot, n, rng):
    """``n`` configurations uniform in the joint limits with every point inside the work cell."""
    lim = robot.joint_limits
    out = []
    while len(out) < n:
        q = rng.uniform(lim[:, 0], lim[:, 1], size=(2 * n, robot.n_joints))
        out.extend(q[robot.within_workcell(q)][: n - len(out)])
    return np.array(out)


def time_in_process(robot, measurements, repeats, **kwargs):
    identify(robot, measurements, **kwargs)  # warm caches, imports
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        result = identify(robot, measurements, **kwargs)
        times.append(time.perf_counter() - t)
    return np.median(times), np.min(times), result


def time_command(path, directory, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "identify", str(path), "-o", str(directory / "result.json")],
                              capture_output=True, text=True)
        times.append(time.perf_counter() - t)
        if done.returncode != 0:
            raise SystemExit(f"command failed: {done.stderr}")
    return np.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="in-process repeats for 18 configs (default 20)")
    args = parser.parse_args(argv)
    robot = load_robot("kr270")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n_configs, repeats, cmd_repeats in ((18, args.repeats, 3), (10_000, 3, 1)):
            rng = np.random.default_rng(n_configs)
            q = feasible_configurations(robot, n_configs, rng)
            m, _ = simulate(robot, q, rng=rng, sigma=0.05, deviation_std=(0.5, 0.03))
            median, best, result = time_in_process(robot, m, repeats, outliers="off")
            line = (f"{n_configs:>6} configs x 3 points: identify() median {median:.4f} s (best {best:.4f} s), "
                    f"{result.iterations} iterations (+{result.before_iterations} for 'before'), "
                    f"sigma {result.sigma:.4f} mm (plain fit, --outliers off)")
            print(line)
            med_d, best_d, detected = time_in_process(robot, m, repeats)
            print(f"{'':>6}   with outlier detection (the default, exclude): median {med_d:.4f} s "
                  f"(best {best_d:.4f} s), ratio {med_d / median:.2f} to the plain fit, "
                  f"{len(detected.outliers)} flagged")
            if n_configs == 18:
                xyz = m.xyz.copy()
                xyz[7] += (0.0, 3.0, 0.0)
                med_o, best_o, bad = time_in_process(robot, dataclasses.replace(m, xyz=xyz), repeats)
                print(f"{'':>6}   with one point +3 mm (found and excluded, refit): median {med_o:.4f} s "
                      f"(best {best_o:.4f} s), ratio {med_o / median:.2f}, "
                      f"{sum(o['excluded'] for o in bad.outliers)} excluded")
                med2, _, two = time_in_process(robot, m, max(3, repeats // 4), method="two-step")
                print(f"{'':>6}   two-step: median {med2:.4f} s, {two.iterations} iterations "
                      f"(step 1: {two.step_iterations[0]}, step 2: {two.step_iterations[1]}), "
                      f"cost relative difference {abs(two.cost - result.cost) / result.cost:.2e}")
            path = tmp / f"meas_{n_configs}.csv"
            path.write_text(measurements_to_csv(m))
            print(f"{'':>6}   whole command (python -m identify, read CSV, write result.json): "
                  f"{time_command(path, tmp, cmd_repeats):.3f} s")


if __name__ == "__main__":
    main()
