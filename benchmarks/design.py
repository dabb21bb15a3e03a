"""Benchmark of the design: relaxation at 10^4 and 10^5 candidates, and the whole default command.

    python benchmarks/design.py [--blas-threads N] [--candidates 10000 100000] [--skip-command]

For each candidate count (KR-270, 33 unknowns, test-pose criterion) a fresh
process generates the candidates, computes the measurement rows and solves
the certified relaxation; it reports the time of each stage, the certified
efficiency, the conic rounds and the peak memory (``tracemalloc`` peak of
Python and NumPy allocations, and the process's peak resident size). Then
``python -m doe design`` with SPEC's defaults is timed end to end.

Targets (issue 4): relaxation < 3 s at 10^4 and < 20 s at 10^5 with peak memory
< 2 GB; whole default command < 20 s (issue 14: <= 10 s).

Scale (issues 14, 15): ``python -m doe design --measurements N`` for N = 18,
120, 2000, 10^5 (<= 20 s, rho0 within 1% of its bound), timed end to end with
its CPU time; ``--candidates 1000000`` (<= 60 s, <= 2 GB peak, certified
efficiency >= 0.999) in a child process with its peak resident size; m = 6 x 3 on kr270 with ``--joint-margin 0`` against a
differential-evolution + SLSQP baseline run here (SLSQP: the refinement without
the prior test), both checked by Monte Carlo. The machine is shared: wall
times under load are longer than CPU times; both are printed.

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


def measurements_case(N, env):
    """``python -m doe design --measurements N`` timed end to end (wall and CPU of the child)."""
    import resource

    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "doe", "design", "--measurements", str(N), "-o", "plan.csv",
                               "--report", "design.json"], cwd=tmp, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(done.stderr)
        doc = json.loads(Path(tmp, "design.json").read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, **doc}


def streamed_case(K, seed):
    """``doe design --candidates K`` in this process (a child of main): time, peak resident memory,
    certificate (no tracemalloc: its bookkeeping inflated the CPU time of this case, 70 s against 42 s)."""
    import resource

    from doe.__main__ import main as doe_main

    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = time.process_time(), time.perf_counter()
        status = doe_main(["design", "--candidates", str(K), "--seed", str(seed), "-o", str(Path(tmp, "plan.csv")),
                           "--report", str(Path(tmp, "design.json"))])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        doc = json.loads(Path(tmp, "design.json").read_text())
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0       # kB -> MB (Linux)
    return {"status": status, "wall_s": wall, "cpu_s": cpu, "peak_rss_MB": rss, **doc}


def few_poses_case(trials=300, de_iterations=300, seed=0):
    """m = 6 x 3 on kr270 with the full joint limits (--joint-margin 0): our plan against
    differential evolution + SLSQP (both predicted, Monte-Carlo, conditioning, prior efficiency)."""
    import numpy as np
    from scipy.optimize import differential_evolution

    import doe
    from doe.criteria import condition_number
    from doe.evaluate import evaluate
    from doe.feasibility import Feasibility
    from doe.information import measurement_rows
    from doe.refinement import refine_poses
    from doe.robustness import prior_efficiency
    from model import load_robot

    robot = load_robot("kr270")
    f = Feasibility.build(robot, joint_margin=0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    r = doe.design(robot, measurements=18, poses=6, feasibility=f)
    ours_time = (time.perf_counter() - t0, time.process_time() - c0)
    space = r.context
    crit, scale, unknowns = space.criterion("test-pose"), space.scale, space.unknowns
    repeats = np.full(6, 3)
    lim = robot.joint_limits
    nj = robot.n_joints

    def values(X):                                  # X: (36, S) -> log rho0^2 of each plan
        S = X.shape[1]
        q = X.T.reshape(S * 6, nj)
        F = measurement_rows(robot, q, unknowns).reshape(S, 6, -1, unknowns.size) * scale
        M = 3.0 * np.einsum("sira,sirb->sab", F, F)
        v = np.log(np.asarray(crit.value(M), dtype=float))
        outside = ~robot.within_workcell(q).reshape(S, 6)
        return np.where(np.isfinite(v), v, 50.0) + 10.0 * outside.sum(axis=1)

    t0, c0 = time.perf_counter(), time.process_time()
    de = differential_evolution(values, bounds=list(zip(np.tile(lim[:, 0], 6), np.tile(lim[:, 1], 6))),
                                maxiter=de_iterations, popsize=15, seed=seed, polish=False, vectorized=True,
                                updating="deferred", tol=1e-8)
    q_de = de.x.reshape(6, nj)
    if not np.all(f.feasible(q_de)):
        q_de = space.q[space.exact("test-pose", 18, 6).indices]        # DE left the box: start from ours
    polished = refine_poses(robot, unknowns, q_de, repeats, crit, scale, feasibility=f, prior=False)
    base_time = (time.perf_counter() - t0, time.process_time() - c0)
    lines = []
    for label, q, (wall, cpu) in (("ours (prior-robust refinement)", r.plan.q, ours_time),
                                  ("DE + SLSQP baseline", polished.q, base_time)):
        F = measurement_rows(robot, q, unknowns)
        M = np.einsum("i,ira,irb->ab", repeats.astype(float), F * scale, F * scale)
        pred = space.rho0(q, repeats)
        e = prior_efficiency(space.prior, unknowns, q, repeats, crit, scale)
        mc = evaluate(robot, doe.Plan(q, repeats), trials=trials, seed=seed + 1)
        lo, hi = mc.mc_ci95
        lines.append(f"{label}: rho0 {pred * 1000:.3f} um predicted, Monte Carlo {mc.mc_rho0 * 1000:.3f} um "
                     f"(95% CI {lo * 1000:.3f}-{hi * 1000:.3f}, {trials} trials), condition {condition_number(M):.3g}, "
                     f"prior efficiency {e:.4f}; {wall:.1f} s wall, {cpu:.1f} s CPU")
    return lines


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
        if f.has_trackers and f.trackers.shape[0] == 1:
            # The Monte Carlo of doe evaluate on the same partial data (each pose's visible points).
            from doe.evaluate import evaluate

            ev = evaluate(robot, plan, trials=200, seed=seed)
            lo, hi = ev.mc_ci95
            extra += (f"; doe evaluate 200 trials: Monte Carlo {ev.mc_rho0 * 1000:.3f} um "
                      f"[{lo * 1000:.3f}, {hi * 1000:.3f}] vs predicted {ev.rho0 * 1000:.3f} um")
        lines.append(f"{label}: rho0 {r.rho0 * 1000:.3f} um (bound {r.bound * 1000:.3f} um), {r.poses} poses, "
                     f"{on_limit} joint values on a limit, constraints hold: {ok}{extra}; "
                     f"{r.candidates} candidates, {wall:.1f} s wall, {cpu:.1f} s CPU")
    return lines


def _child_case(flag, K, seed, env):
    """This script's ``flag K`` case in a fresh process (its own peak memory): the JSON it prints
    last, or None (its stderr printed) when it failed."""
    done = subprocess.run([sys.executable, __file__, flag, str(K), "--seed", str(seed)],
                          env=env, capture_output=True, text=True)
    if done.returncode != 0:
        print(done.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, nargs="+", default=[10000, 100000])
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="set OPENBLAS/OMP/MKL_NUM_THREADS for the measured processes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-command", action="store_true")
    parser.add_argument("--skip-feasibility", action="store_true")
    parser.add_argument("--measurements", type=int, nargs="*", default=[18, 120, 2000, 100000],
                        help="N of the --measurements cases (issue 15)")
    parser.add_argument("--streamed", type=int, nargs="*", default=[1000000],
                        help="candidate counts of the whole-command streamed cases (issue 14)")
    parser.add_argument("--skip-few-poses", action="store_true", help="leave out the m = 6 baseline")
    parser.add_argument("--trials", type=int, default=300, help="Monte-Carlo trials of the m = 6 case")
    parser.add_argument("--case", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--streamed-case", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.case is not None:
        print(json.dumps(relaxation_case(args.case, args.seed)))
        return 0
    if args.streamed_case is not None:
        print(json.dumps(streamed_case(args.streamed_case, args.seed)))
        return 0

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if args.blas_threads:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = str(args.blas_threads)
    print(f"design benchmark (KR-270, test-pose criterion), BLAS threads: "
          f"{args.blas_threads or 'default'}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for K in args.candidates:
        r = _child_case("--case", K, args.seed, env)
        if r is None:
            return 1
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
    for N in args.measurements:
        r = measurements_case(N, env)
        print(f"python -m doe design --measurements {N}: {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU "
              f"(time_s {r['time_s']:.2f}); rho0 {r['rho0'] * 1000:.4f} um, bound {r['bound'] * 1000:.4f} um, "
              f"rho0/bound {r['rho0'] / r['bound']:.4f}; {r['poses']} poses")
    for K in args.streamed:
        r = _child_case("--streamed-case", K, args.seed, env)
        if r is None:
            return 1
        print(f"python -m doe design --candidates {K}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU; peak "
              f"resident memory {r['peak_rss_MB']:.0f} MB; certified "
              f"efficiency {r['efficiency']:.6f}; rho0 {r['rho0'] * 1000:.3f} um, bound {r['bound'] * 1000:.3f} um")
    if not args.skip_few_poses:
        print("m = 6 x 3 on kr270, --joint-margin 0 (in this process):")
        for line in few_poses_case(trials=args.trials, seed=args.seed):
            print("  " + line)
    if not args.skip_feasibility:
        print("feasibility (N = 18, 10^4 candidates, in this process):")
        for line in feasibility_cases(seed=args.seed):
            print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
