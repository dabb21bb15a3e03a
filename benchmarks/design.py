"""Benchmark of the design: relaxation at 10^4 and 10^5 candidates, and the whole default command.

    python benchmarks/design.py [--blas-threads N] [--candidates 10000 100000] [--skip-command]

For each candidate count (KR-270, 33 unknowns, test-pose criterion) a fresh
process generates the candidates, computes the measurement rows and solves
the certified relaxation; it reports the time of each stage, the certified
efficiency, the conic rounds and the peak memory (``tracemalloc`` peak of
Python and NumPy allocations, and the process's peak resident size). Then
``python -m doe design`` with SPEC's defaults is timed end to end.

Targets (issue 4): relaxation < 3 s at 10^4 and < 20 s at 10^5 with peak memory
< 2 GB; whole default command < 20 s.

Feasibility figures (issue 14, ``--skip-feasibility`` to leave them out): the
default KR-270 plan with the joint margin 0 and 2 deg (poses on a limit); with
reflector normals along the tool axis and one tracker 3 m in front
(3000, 0, 1000) mm, rho0 with visibility against rho0 without it; two
placements (3000, 0, 1000) and (0, -3000, 1000) mm; a floor keep-out box
(z <= 0 mm) and a box on the forearm of the default plan's first pose. Every
plan is checked against its constraints here.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def relaxation_case(K, seed):
    import resource
    import tracemalloc

    tracemalloc.start()
    import numpy as np

    from doe.candidates import generate_candidates
    from doe.criteria import make_criterion
    from doe.information import test_pose_rows
    from doe.optimal_design import _rows_scaled
    from doe.relaxation import column_scale, solve_relaxation
    from model import load_robot
    from model.unknowns import Unknowns

    import scipy.stats  # noqa: F401  (its import is not the candidates' time)

    robot = load_robot("kr270")
    unknowns = Unknowns.build(robot)
    t0 = time.perf_counter()
    q = generate_candidates(robot, K, seed)
    t1 = time.perf_counter()
    F = _rows_scaled(robot, q, unknowns)
    scale = column_scale(F)
    F *= scale
    t2 = time.perf_counter()
    crit = make_criterion("test-pose", n_parameters=unknowns.n_parameters, scale=scale,
                          J0=test_pose_rows(robot, robot.test_pose, unknowns))
    rd = solve_relaxation(F, crit)
    t3 = time.perf_counter()
    _, peak = tracemalloc.get_traced_memory()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0       # kB -> MB (Linux)
    return {
        "candidates": K, "unknowns": unknowns.size,
        "candidates_s": t1 - t0, "rows_s": t2 - t1, "relaxation_s": t3 - t2,
        "first_order_s": rd.timings["first_order"], "conic_s": rd.timings["conic"],
        "certificate_s": rd.timings["certificate"],
        "efficiency": rd.efficiency, "status": rd.status, "solver": rd.solver, "rounds": rd.rounds,
        "working_set": int(rd.working_set.size), "support": int(rd.support.size),
        "bound_rho0_N18_mm": 0.01 * float(np.sqrt(rd.value / 18)),
        "tracemalloc_peak_MB": peak / 2 ** 20, "peak_rss_MB": rss,
    }


def command_case(env):
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "doe", "design", "-o", "plan.csv",
                               "--report", "design.json"], cwd=tmp, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            raise RuntimeError(done.stderr)
        doc = json.loads(Path(tmp, "design.json").read_text())
    return {"wall_s": wall, **doc}, done.stdout


def feasibility_cases(candidates=10000, seed=0):
    """Lines of the feasibility figures (in this process)."""
    import numpy as np

    import doe
    from doe.feasibility import Feasibility
    from model import load_robot

    kr270 = load_robot("kr270")
    normals = kr270.replace(normals=np.tile([1.0, 0.0, 0.0], (3, 1)))
    floor = kr270.replace(keep_out=((np.array([-5000.0, -5000.0, -1000.0]), np.array([5000.0, 5000.0, 0.0])),))
    front, side = [3000.0, 0.0, 1000.0], [0.0, -3000.0, 1000.0]
    cases = [
        ("kr270, joint margin 0", kr270, dict(joint_margin=0.0)),
        ("kr270, joint margin 2 deg (default)", kr270, {}),
        ("kr270 + normals, no tracker (every point seen)", normals, {}),
        ("kr270 + normals, tracker (3000, 0, 1000)", normals, dict(trackers=[front])),
        ("kr270 + normals, trackers (3000, 0, 1000), (0, -3000, 1000)", normals, dict(trackers=[front, side])),
        ("kr270, floor keep-out z <= 0", floor, {}),
        ("kr270, keep-out box on the forearm of the default plan's pose 1", None, {}),
    ]
    lines = []
    default_plan = None
    for label, robot, kw in cases:
        if robot is None:
            # A 200 mm cube around the middle of the forearm (joint 3 -> 4) at the first pose of
            # the default plan: that plan enters it, the new one must not.
            o = kr270.joint_origins(default_plan.q[:1])[0]
            centre = (o[2] + o[3]) / 2.0
            robot = kr270.replace(keep_out=((centre - 100.0, centre + 100.0),))
            entered = not Feasibility.build(robot).feasible(default_plan.q[:1])[0]
            label += f" (entered by the default plan: {entered})"
        f = Feasibility.build(robot, **kw)
        t0, c0 = time.perf_counter(), time.process_time()
        r = doe.design(robot, candidates=candidates, seed=seed, feasibility=f)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if "default" in label and default_plan is None:
            default_plan = r.plan
        plan = r.plan
        lim = robot.joint_limits
        on_limit = int(np.sum(np.isclose(plan.q, lim[:, 0], atol=1e-6) | np.isclose(plan.q, lim[:, 1], atol=1e-6)))
        ok = bool(np.all(f.feasible(plan.q)))
        extra = ""
        if f.has_trackers:
            st = np.array([f.station_ids.index(s) for s in plan.stations])
            ok &= bool(np.array_equal(f.visible(plan.q, st), plan.points))
            per = ", ".join(f"{sid}: {int(np.sum(plan.repeats[st == k]))}" for k, sid in enumerate(f.station_ids))
            extra = (f"; visible points per measurement {np.sum(plan.points * plan.repeats[:, None]) / r.measurements:.2f}"
                     f" of {robot.n_points}; measurements per station {per}")
        lines.append(f"{label}: rho0 {r.rho0 * 1000:.3f} um (bound {r.bound * 1000:.3f} um), {r.poses} poses, "
                     f"{on_limit} joint values on a limit, constraints hold: {ok}{extra}; "
                     f"{r.candidates} candidates, {wall:.1f} s wall, {cpu:.1f} s CPU")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, nargs="+", default=[10000, 100000])
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="set OPENBLAS/OMP/MKL_NUM_THREADS for the measured processes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-command", action="store_true")
    parser.add_argument("--skip-feasibility", action="store_true")
    parser.add_argument("--case", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case is not None:
        print(json.dumps(relaxation_case(args.case, args.seed)))
        return 0

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if args.blas_threads:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = str(args.blas_threads)
    print(f"design benchmark (KR-270, test-pose criterion), BLAS threads: "
          f"{args.blas_threads or 'default'}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for K in args.candidates:
        done = subprocess.run([sys.executable, __file__, "--case", str(K), "--seed", str(args.seed)],
                              env=env, capture_output=True, text=True)
        if done.returncode != 0:
            print(done.stderr)
            return 1
        r = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"K = {K:>7}: relaxation {r['relaxation_s']:.2f} s (first-order {r['first_order_s']:.2f}, "
              f"conic {r['conic_s']:.2f} in {r['rounds']} round(s), certificate {r['certificate_s']:.2f}); "
              f"efficiency {r['efficiency']:.6f} ({r['status']}, {r['solver']}), support {r['support']}, "
              f"working set {r['working_set']}; candidates {r['candidates_s']:.2f} s, rows {r['rows_s']:.2f} s; "
              f"peak memory {r['tracemalloc_peak_MB']:.0f} MB traced, {r['peak_rss_MB']:.0f} MB resident; "
              f"bound rho0(N=18) {r['bound_rho0_N18_mm'] * 1000:.3f} um")
    if not args.skip_command:
        r, _ = command_case(env)
        print(f"python -m doe design (defaults): {r['wall_s']:.2f} s wall (time_s {r['time_s']:.2f}); "
              f"rho0 {r['rho0'] * 1000:.3f} um, bound {r['bound'] * 1000:.3f} um, efficiency "
              f"{r['efficiency']:.6f}, random {r['random_rho0'] * 1000:.3f} um, "
              f"D-optimal {r['d_optimal_rho0'] * 1000:.3f} um, {r['poses']} poses")
    if not args.skip_feasibility:
        print("feasibility (N = 18, 10^4 candidates, in this process):")
        for line in feasibility_cases(seed=args.seed):
            print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
