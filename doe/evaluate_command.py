"""``python -m doe evaluate PLAN.csv [--trials T] ...``: predicted and Monte-Carlo rho0."""

import json
import sys

import numpy as np

from model.cli_support import check_outputs, parse_names, parse_test_poses, robot_input, write_files_atomic
from model.errors import UserError

__all__ = ["run", "evaluation_document", "monte_carlo_warnings"]


def _finite(x):
    """JSON has no NaN: non-finite numbers (e.g. a CI from one trial) are null."""
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def monte_carlo_warnings(result, max_failure_fraction=0.01):
    """Warnings on a Monte-Carlo result that would otherwise pass unnoticed.

    * failed trials (identification or compensation failed) are the worst ones, so
      leaving them out biases ``mc_rho0`` low;
    * a predicted rho0 outside the Monte-Carlo 95% interval means the linearised
      prediction does not hold for this plan (e.g. a nearly singular plan whose
      accuracy rests on the nominal geometry).
    """
    out = []
    if result.failures > max_failure_fraction * result.trials:
        out.append(f"{result.failures} of {result.trials} trials failed and are left out: "
                   "the Monte-Carlo rho0 is then biased low")
    lo, hi = result.mc_ci95
    if np.isfinite(lo) and np.isfinite(hi) and not lo <= result.rho0 <= hi:
        out.append(f"the predicted rho0 {result.rho0:.6g} mm lies outside the Monte-Carlo 95% interval "
                   f"[{lo:.6g}, {hi:.6g}] mm: the linearised prediction does not hold for this plan "
                   "(nearly singular, or deviations too large for it)")
    return out


def evaluation_document(result, *, robot, plan, plan_path, test_poses, sigma, known, fix, seed,
                        deviation_std):
    """``evaluate.json`` (SPEC: ``rho0``, with trials ``mc_rho0``, ``mc_ci95``, ``trials``)."""
    doc = {
        "schema_version": 1,
        "rho0": result.rho0,
        "robot": robot.name,
        "plan": str(plan_path),
        "measurements": plan.measurements,
        "poses": plan.poses,
        "test_poses": [[float(v) for v in q] for q in np.atleast_2d(test_poses)],
        "sigma": sigma,
        "known": list(known),
        "fix": list(fix),
    }
    if result.trials:
        doc.update({
            "mc_rho0": _finite(result.mc_rho0),
            "mc_ci95": [_finite(v) for v in result.mc_ci95],
            "trials": result.trials,
            "failures": result.failures,
            "uncompensated_rms": _finite(result.uncompensated_rms),
            "mc_rho0_per_test_pose": [_finite(v) for v in np.sqrt(np.nanmean(result.errors ** 2, axis=0))],
            "compensation": "position-only" if result.position_only else "full pose",
            "deviation_std": list(deviation_std),
            "seed": seed,
            "time_s": result.time_s,
        })
    else:
        doc["trials"] = 0
    return doc


def run(args):
    from model import load_robot
    from model.unknowns import parse_known

    from .evaluate import ProgressBar, evaluate
    from model.units import units_from_args

    from .plan import check_plan, read_plan
    from .simulate import DEFAULT_DEVIATION_STD

    check_outputs([("--report", args.report), ("--html", args.html)],
                  [("plan", args.plan), robot_input(args.robot)])
    robot = load_robot(args.robot)
    units = units_from_args(args)
    plan = read_plan(args.plan, robot, units)
    check_plan(plan, robot, args.plan, "python -m doe evaluate")
    known = robot.known if args.known is None else parse_known(args.known)
    fix = parse_names(args.fix)
    for name in fix:
        robot.parameter_index(name)
    if args.test_pose:
        test_poses = parse_test_poses(args.test_pose, robot, units)
    elif robot.test_pose is not None:
        test_poses = robot.test_pose[None, :]
    else:
        raise UserError(f"robot {robot.name} has no test pose: give --test-pose=Q1,...,Q{robot.n_joints}")
    from model.ranges import MAX_SIGMA_MM, check_number

    check_number(args.sigma, MAX_SIGMA_MM, f"--sigma {args.sigma}", "mm", positive=True)
    if args.trials < 0:
        raise UserError(f"--trials {args.trials}: expected a number of trials >= 0")
    progress = ProgressBar(args.trials) if args.trials else None
    result = evaluate(robot, plan, test_poses=test_poses, sigma=args.sigma, known=known, fix=fix,
                      trials=args.trials, seed=args.seed, progress=progress, source=str(args.plan))
    print(f"plan {args.plan}: {plan.measurements} measurements, {plan.poses} poses, sigma {args.sigma} mm")
    if plan.has_stations:
        seen = int(np.sum(plan.visible(robot.n_points) * plan.repeats[:, None]))
        print(f"stations {','.join(plan.station_ids)} and the points each pose shows from the plan "
              f"({seen} of {plan.measurements * robot.n_points} points measured)")
    print(f"rho0 predicted       {result.rho0:.6f} mm")
    if result.trials:
        if result.failures >= result.trials:
            raise UserError(f"{args.plan}: every one of the {result.trials} Monte-Carlo trials failed "
                            "(identification or compensation); check --sigma and the plan")
        lo, hi = result.mc_ci95
        print(f"rho0 Monte Carlo     {result.mc_rho0:.6f} mm  (95% CI {lo:.6f} to {hi:.6f}, "
              f"{result.trials} trials, {result.mc_rho0 / result.rho0 - 1:+.1%} vs predicted)")
        print(f"uncompensated error  {result.uncompensated_rms:.6f} mm RMS")
        if result.failures:
            print(f"failed trials        {result.failures} (left out)", file=sys.stderr)
        for message in monte_carlo_warnings(result):
            print(f"python -m doe evaluate: warning: {message}", file=sys.stderr)
    if args.report or args.html:
        doc = evaluation_document(result, robot=robot, plan=plan, plan_path=args.plan, test_poses=test_poses,
                                  sigma=args.sigma, known=known, fix=fix, seed=args.seed,
                                  deviation_std=DEFAULT_DEVIATION_STD)
        text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
        files = [(args.report, text)] if args.report else []
        if args.html:
            from model.provenance import provenance, robot_source

            from .evaluate_html import evaluation_html

            prov = provenance("python -m doe", getattr(args, "argv", []),
                              [("plan", args.plan), robot_source(args.robot)])
            warnings = monte_carlo_warnings(result) if result.trials else []
            files.append((args.html, evaluation_html(json.loads(text), result, robot=robot, plan=plan,
                                                     test_poses=test_poses, provenance=prov,
                                                     warnings=warnings)))
        write_files_atomic(files)
    return 0
