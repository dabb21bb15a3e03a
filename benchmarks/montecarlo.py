"""Monte-Carlo rho0 of the default KR-270 plan: time and agreement with the prediction.

    python benchmarks/montecarlo.py [--trials 1000] [--plan plan.csv]

The plan is ``python -m doe design``'s default (18 measurements at the
paper's test pose, sigma 0.01 mm) unless ``--plan`` is given. Each trial:
simulate (true robot with random deviations, random station, perturbed tool
points) -> identify -> compensate the test pose -> TCP distance to the nominal
target with the true robot. Targets: under 30 s for 1000 trials, Monte-Carlo
rho0 within 10% of the predicted one.
"""

import argparse
import sys
import time


import model
from doe.evaluate import ProgressBar, evaluate


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--plan", default=None, help="plan CSV (default: doe.design's default plan)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sigma", type=float, default=0.01)
    args = p.parse_args(argv)
    robot = model.load_robot("kr270")
    if args.plan:
        from doe.plan import read_plan

        plan = read_plan(args.plan, robot)
        design_time = 0.0
    else:
        import doe

        t = time.perf_counter()
        plan = doe.design(robot, sigma=args.sigma, seed=args.seed).plan
        design_time = time.perf_counter() - t
    print(f"kr270 plan: {plan.measurements} measurements, {plan.poses} poses"
          + (f" (designed in {design_time:.1f} s)" if design_time else ""))
    result = evaluate(robot, plan, sigma=args.sigma, trials=args.trials, seed=args.seed,
                      progress=ProgressBar(args.trials))
    lo, hi = result.mc_ci95
    ratio = result.mc_rho0 / result.rho0 - 1
    per_trial = result.time_s / args.trials * 1e3
    print(f"rho0 predicted    {result.rho0 * 1e3:8.3f} um")
    print(f"rho0 Monte Carlo  {result.mc_rho0 * 1e3:8.3f} um  95% CI [{lo * 1e3:.3f}, {hi * 1e3:.3f}] um  "
          f"({ratio:+.1%}; target within 10%: {'yes' if abs(ratio) <= 0.10 else 'NO'})")
    print(f"uncompensated     {result.uncompensated_rms * 1e3:8.1f} um RMS; failed trials {result.failures}")
    print(f"time              {result.time_s:8.2f} s for {args.trials} trials ({per_trial:.1f} ms per trial; "
          f"target 1000 trials under 30 s: {'yes' if per_trial * 1000 / 1e3 < 30 else 'NO'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
