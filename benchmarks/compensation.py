"""Compensation of Cartesian programs (issue 10): whole-command time and honesty of ``error``.

    python benchmarks/compensation.py [--targets 10000] [--seeds 50] [--per-seed 1000]

1. Speed: ``python -m identify compensate`` on a 10,000-row KUKA-style (x,y,z,a,b,c)
   program, timed as a whole process (import, reading, nominal IK by continuity,
   compensation, predicted error, writing). Target: under 10 s.
2. Honesty of the predicted error: per seed, simulate the default 18-measurement
   plan (``doe.design``'s, sigma 0.01 mm) on a perturbed kr270, identify, write
   result.json, compensate 1,000 Cartesian targets (spread over the joint space,
   joint columns choosing the branch) through the command, and drive
   the TRUE robot with the output joints; per seed the mean over targets of
   (actual TCP error / predicted ``error``)^2. One seed cannot show calibration
   (all targets share one parameter error); the mean over seeds must lie within
   15 % of 1.
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import identify
import model
from doe.simulate import simulate
from identify.__main__ import main as identify_main
from identify.compensate import CalibratedModel
from model.inverse_kinematics import ToolFrame, tool_pose
from model.orientation import orientation_from_rotation


def program(robot, n, rng):
    """n joint configurations within the limits (margin 5 deg) away from the wrist (|q5| >= 10 deg) and
    elbow (|q3 - 2| >= 10 deg: the arm stretched, where a target of the nominal robot can lie beyond the
    reach of the real one) singularities, and their TCP poses."""
    lim = robot.joint_limits
    q = rng.uniform(lim[:, 0] + 5, lim[:, 1] - 5, size=(n, robot.n_joints))
    q[:, 4] = np.sign(q[:, 4]) * np.maximum(np.abs(q[:, 4]), 10.0)
    elbow = np.abs(q[:, 2] - 2.0) < 10.0
    q[elbow, 2] = 2.0 + np.where(q[elbow, 2] >= 2.0, 10.0, -10.0)
    R, p = tool_pose(robot, ToolFrame.at(robot.tcp), q)
    return q, R, p


def smooth_program(robot, n):
    """A continuous path of n targets (a welding or milling program), as TCP poses."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    q = np.array([0.0, -70.0, 60.0, 0.0, 60.0, 0.0]) + np.array([120.0, 40.0, 50.0, 120.0, 40.0, 150.0]) * \
        np.sin(2 * np.pi * (t * np.array([1.0, 2.0, 1.5, 3.0, 2.5, 1.7]) + 0.1))
    R, p = tool_pose(robot, ToolFrame.at(robot.tcp), q)
    return q, R, p


def write_abc(path, R, p, q=None):
    """A KUKA-style program; with ``q``, joint columns that choose each target's branch (as S and T do)."""
    abc = orientation_from_rotation(R, "abc")
    with open(path, "w") as f:
        f.write("id,x,y,z,a,b,c" + ("".join(f",q{j}" for j in range(1, 7)) if q is not None else "") + "\n")
        for k in range(len(p)):
            values = (*p[k], *abc[k], *(q[k] if q is not None else ()))
            f.write(f"P{k}," + ",".join(repr(float(v)) for v in values) + "\n")


def speed(robot, n, directory):
    _, truth = simulate(robot, np.array([[76.7, -56.9, 89.3, 45.1, 76.0, 57.2]] * 1), rng=np.random.default_rng(0))
    from doe.simulate import truth_document

    result = directory / "truth.json"
    result.write_text(json.dumps(truth_document(truth)))
    _, R, p = smooth_program(robot, n)
    targets = directory / "program.csv"
    write_abc(targets, R, p)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    times = []
    for _ in range(2):
        t = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "identify", "compensate", str(targets), "--result", str(result),
                              "-o", str(directory / "out.csv")], capture_output=True, text=True, env=env)
        times.append(time.perf_counter() - t)
        if run.returncode != 0:
            sys.exit(f"compensate failed: {run.stderr}")
    rows = list(csv.DictReader((directory / "out.csv").open()))
    ok = sum(r["status"] == "ok" for r in rows)
    print(f"speed: {n} Cartesian targets, whole command {min(times):.2f} s (best of 2; {times[0]:.2f}, "
          f"{times[1]:.2f}); {ok} ok; target < 10 s: {'yes' if min(times) < 10 else 'NO'}")


def honesty(robot, seeds, per_seed, directory, sigma=0.01):
    import doe

    t = time.perf_counter()
    plan = doe.design(robot, sigma=sigma, seed=0).plan
    print(f"honesty: default plan ({plan.measurements} measurements, {plan.poses} poses) designed in "
          f"{time.perf_counter() - t:.1f} s; {seeds} seeds x {per_seed} Cartesian targets, sigma {sigma} mm")
    q_program, R, p = program(robot, per_seed, np.random.default_rng(12345))
    targets = directory / "targets.csv"
    write_abc(targets, R, p, q_program)
    ratios, errors, actuals, failed = [], [], [], 0
    t = time.perf_counter()
    for seed in range(seeds):
        measurements, truth = simulate(robot, plan, rng=np.random.default_rng(1000 + seed), sigma=sigma)
        result = identify.identify(robot, measurements)
        (directory / "result.json").write_text(json.dumps(identify.result_document(result, robot)))
        out = directory / "out.csv"
        status = identify_main(["compensate", str(targets), "--result", str(directory / "result.json"),
                                "-o", str(out), "--keep-going"])
        assert status == 0
        rows = list(csv.DictReader(out.open()))
        good = [k for k, r in enumerate(rows) if r["status"] == "ok"]
        failed += per_seed - len(good)
        q = np.array([[float(rows[k][f"q{j}"]) for j in range(1, 7)] for k in good])
        error = np.array([float(rows[k]["error"]) for k in good])
        true = CalibratedModel(robot, truth.deviations, truth.tool_points)
        _, true_tool = true.tool_frames()
        _, p_true = tool_pose(true.identified_robot(), true_tool, q)
        actual = np.linalg.norm(p_true - p[good], axis=1)
        ratios.append(np.mean((actual / error) ** 2))
        errors.append(np.sqrt(np.mean(error ** 2)))
        actuals.append(np.sqrt(np.mean(actual ** 2)))
    ratios = np.array(ratios)
    mean = ratios.mean()
    half = 1.96 * ratios.std(ddof=1) / np.sqrt(seeds)
    print(f"  per seed: RMS predicted error {np.mean(errors) * 1e3:.2f} um, RMS actual {np.mean(actuals) * 1e3:.2f} um "
          f"(means over seeds); mean ratio^2 per seed: min {ratios.min():.3f}, median {np.median(ratios):.3f}, "
          f"max {ratios.max():.3f}")
    print(f"  mean over {seeds} seeds of mean (actual/predicted)^2 = {mean:.4f}  (95% CI [{mean - half:.4f}, "
          f"{mean + half:.4f}]); within 15% of 1: {'yes' if abs(mean - 1) <= 0.15 else 'NO'}; "
          f"rows not corrected: {failed}; {time.perf_counter() - t:.1f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--targets", type=int, default=10000)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--per-seed", type=int, default=1000)
    args = ap.parse_args(argv)
    robot = model.load_robot("kr270")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        if args.targets:
            speed(robot, args.targets, d)
        if args.seeds:
            honesty(robot, args.seeds, args.per_seed, d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
