"""Benchmark: positions + identification Jacobian of kr270 for 100,000 configurations x 3 points.

Run after ``python -m pip install -e .``::

    python benchmarks/kinematics.py [--configs 100000] [--repeats 5] [--baseline-configs 1000]

Prints the best wall time of ``Robot.positions`` + ``Robot.parameter_jacobian``
over a few runs (target: under 1 s), the peak memory the call allocates
(tracemalloc, in a separate run), and the ratio to a naive baseline measured
in the same process: one 4x4 homogeneous product per element and
configuration, the Jacobian by inserting each element's derivative matrix into
the product, timed on fewer configurations and extrapolated linearly. The
baseline also cross-checks the numbers (largest difference printed).
"""

import argparse
import resource
import time
import tracemalloc

import numpy as np

import model
from model.identifiability import random_configurations

DEG = np.pi / 180.0


def elementary(transform, value):
    """4x4 homogeneous matrix of Tx..Rz at ``value`` [mm or deg] and its derivative per unit."""
    T, dT = np.eye(4), np.zeros((4, 4))
    a = "xyz".index(transform[1])
    if transform[0] == "T":
        T[a, 3] = value
        dT[a, 3] = 1.0
        return T, dT
    i, j = (a + 1) % 3, (a + 2) % 3
    c, s = np.cos(value * DEG), np.sin(value * DEG)
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    dT[i, i], dT[i, j], dT[j, i], dT[j, j] = -s * DEG, -c * DEG, c * DEG, -s * DEG
    return T, dT


def naive_positions_and_jacobian(robot, q):
    """Per configuration, per element 4x4 products: positions (K, n, 3) and Jacobian (K, n, 3, n_params)."""
    chain = robot.chain
    joints = {e.joint: i for i, e in enumerate(chain) if e.joint is not None}
    params = [i for i, e in enumerate(chain) if e.param is not None]
    u = np.hstack([robot.tool_points, np.ones((robot.n_points, 1))]).T     # (4, n)
    K = q.shape[0]
    positions = np.empty((K, robot.n_points, 3))
    jacobian = np.empty((K, robot.n_points, 3, len(params)))
    for k in range(K):
        values = [e.value for e in chain]
        for joint, i in joints.items():
            values[i] += chain[i].direction * q[k, joint - 1]
        mats = [elementary(e.transform, v) for e, v in zip(chain, values)]
        total = np.eye(4)
        for T, _ in mats:
            total = total @ T
        positions[k] = (total @ u)[:3].T
        for col, i in enumerate(params):
            product = np.eye(4)
            for m, (T, dT) in enumerate(mats):
                product = product @ (dT if m == i else T)
            jacobian[k, :, :, col] = (product @ u)[:3].T
    return positions, jacobian


def fast(robot, q):
    return robot.positions(q), robot.parameter_jacobian(q)


def best_time(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times), times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="kr270")
    parser.add_argument("--configs", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline-configs", type=int, default=1_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target", type=float, default=1.0, help="seconds")
    args = parser.parse_args(argv)

    robot = model.load_robot(args.robot)
    rng = np.random.default_rng(args.seed)
    q = random_configurations(robot, args.configs, rng)
    n_par = len(robot.parameter_names)
    print(f"robot {robot.name}: {args.configs} configurations x {robot.n_points} points, "
          f"{n_par} parameters, chunk {robot.chunk_size}")

    fast(robot, q[:10])  # warm-up
    t_pos, _ = best_time(lambda: robot.positions(q), args.repeats)
    t_jac, _ = best_time(lambda: robot.parameter_jacobian(q), args.repeats)
    t_both, runs = best_time(lambda: fast(robot, q), args.repeats)
    verdict = "meets" if t_both < args.target else "MISSES"
    print(f"positions            best of {args.repeats}: {t_pos:8.3f} s")
    print(f"parameter_jacobian   best of {args.repeats}: {t_jac:8.3f} s")
    print(f"positions + Jacobian best of {args.repeats}: {t_both:8.3f} s "
          f"(runs {', '.join(f'{t:.3f}' for t in runs)}); {verdict} the {args.target:g} s target")

    tracemalloc.start()
    p, J = fast(robot, q)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    result_mb = (p.nbytes + J.nbytes) / 1e6
    print(f"peak memory allocated during the call: {peak / 1e6:8.1f} MB "
          f"(results themselves {result_mb:.1f} MB); process max RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.1f} MB")
    del p, J

    qb = q[:args.baseline_configs]
    start = time.perf_counter()
    p_naive, J_naive = naive_positions_and_jacobian(robot, qb)
    t_naive = time.perf_counter() - start
    extrapolated = t_naive * args.configs / qb.shape[0]
    p_fast, J_fast = fast(robot, qb)
    print(f"naive 4x4 baseline: {t_naive:.3f} s for {qb.shape[0]} configurations -> "
          f"{extrapolated:.1f} s extrapolated to {args.configs}; speed-up x{extrapolated / t_both:.0f}")
    print(f"largest difference to the baseline: positions {np.max(np.abs(p_fast - p_naive)):.2e} mm, "
          f"Jacobian {np.max(np.abs(J_fast - J_naive)):.2e} mm/unit")


if __name__ == "__main__":
    main()
