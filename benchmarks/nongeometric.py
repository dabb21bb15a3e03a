"""Issue 11's figures: gravity compliance on the kr270, honesty, model choice, design.

    python benchmarks/nongeometric.py [--part honesty|compare|design|table|all] [--seeds N] [--trials T]

The reference case: kr270 with true gravity compliance of joints 2 and 3
(lumped unit-mass coefficients c2 = c3 = 0.3734 deg per kN·m, the TCP
deflection reaching 0.5 mm over 2,000 feasible poses), tracker noise 0.01 mm,
60 random feasible poses, true geometric deviations drawn (0.5 mm, 0.05 deg).

- honesty: over --seeds (100) campaigns, the geometric fit's sigma against the
  noise, and z = (c_hat - c) / std of the gravity model for c2 and c3: mean,
  std, and the test's acceptance bands (family-wise false failure 1e-3).
- compare: over --seeds (200) campaigns without compliance, how often
  ``compare`` (default models, 6 folds) picks geometric; and with compliance
  how often it picks gravity (over min(seeds, 50)).
- design: ``doe design`` with the compliance unknowns (18 measurements, the
  paper's test pose), predicted rho0 against --trials (1000) Monte-Carlo trials.
- table: the ``compare`` table of one honest simulation of the reference case.
"""

import argparse
import sys
import time

import numpy as np
from scipy import stats

import model
from doe.candidates import generate_candidates
from doe.simulate import simulate
from identify import identify
from model.nongeometric import with_terms

C_TRUE = {"c2": 0.3734, "c3": 0.3734}
SIGMA = 0.01


def _setting():
    kr270 = model.load_robot("kr270")
    gravity = with_terms(kr270, (2, 3))
    q = generate_candidates(kr270, 2000, seed=1)
    deflection = np.linalg.norm(gravity.positions(q, C_TRUE, gravity.tcp[None])
                                - kr270.positions(q, None, kr270.tcp[None]), axis=-1)
    poses = q[np.random.default_rng(0).choice(len(q), 60, replace=False)]
    return kr270, gravity, poses, float(deflection.max())


def _campaign(robot, poses, seed, compliance):
    """Measurements with random geometric deviations and (or not) the reference compliance."""
    rng = np.random.default_rng(seed)
    m, truth = simulate(robot, poses, rng=rng, sigma=SIGMA, deviation_std=(0.5, 0.05, 0.0))
    if compliance:
        dev = truth.deviations.copy()
        for name, c in C_TRUE.items():
            dev[robot.parameter_index(name)] = c
        m, truth = simulate(robot, poses, rng=np.random.default_rng(seed), sigma=SIGMA, deviations=dev)
    return m, truth


def honesty(seeds):
    kr270, gravity, poses, deflection = _setting()
    print(f"reference case: c2 = c3 = {C_TRUE['c2']} deg/kN·m, largest TCP deflection {deflection:.3f} mm, "
          f"{len(poses)} poses, noise {SIGMA} mm")
    z = {n: [] for n in C_TRUE}
    ratio = []
    t = time.perf_counter()
    for seed in range(seeds):
        m, _ = _campaign(gravity, poses, seed, True)
        ratio.append(identify(kr270, m, before=False, residual_analysis=False, outliers="off").sigma / SIGMA)
        r = identify(gravity, m, before=False, residual_analysis=False, outliers="off")
        for n in z:
            k = r.unknowns.index(n)
            z[n].append((r.estimate[k] - C_TRUE[n]) / r.std[k])
    a = 1.25e-4
    band_mean = stats.norm.ppf(1 - a) / np.sqrt(seeds)
    band_var = (stats.chi2.ppf(a, seeds - 1) / (seeds - 1), stats.chi2.ppf(1 - a, seeds - 1) / (seeds - 1))
    print(f"geometric fit: sigma / noise median {np.median(ratio):.2f} (min {np.min(ratio):.2f}) over {seeds} seeds")
    for n, v in z.items():
        v = np.array(v)
        ok = abs(v.mean()) < band_mean and band_var[0] < v.var(ddof=1) < band_var[1]
        print(f"gravity model {n}: z mean {v.mean():+.3f} (band +-{band_mean:.3f}), z var {v.var(ddof=1):.3f} "
              f"(band {band_var[0]:.3f}..{band_var[1]:.3f}): {'honest' if ok else 'NOT honest'}")
    print(f"({time.perf_counter() - t:.1f} s)")


def compare(seeds):
    from identify.compare import DEFAULT_MODELS, compare_models, parse_models

    kr270, gravity, poses, _ = _setting()
    models = parse_models(",".join(DEFAULT_MODELS), kr270)
    t = time.perf_counter()
    picks = {}
    for seed in range(seeds):
        m, _ = _campaign(kr270, poses, seed, False)
        best = compare_models(models, m).best
        picks[best] = picks.get(best, 0) + 1
    rate = picks.get("geometric", 0) / seeds
    lo = stats.beta.ppf(0.025, picks.get("geometric", 0), seeds - picks.get("geometric", 0) + 1)
    print(f"without compliance: geometric chosen in {rate:.1%} of {seeds} seeds (95% lower bound {lo:.1%}); "
          f"choices {picks}; target >= 90%: {'yes' if rate >= 0.9 else 'NO'} ({time.perf_counter() - t:.0f} s)")
    n = min(seeds, 50)
    picks = {}
    for seed in range(n):
        m, _ = _campaign(gravity, poses, 1000 + seed, True)
        best = compare_models(models, m).best
        picks[best] = picks.get(best, 0) + 1
    print(f"with compliance: gravity chosen in {picks.get('gravity', 0) / n:.1%} of {n} seeds; choices {picks}")


def design(trials):
    import doe
    from doe.evaluate import evaluate

    robot = with_terms(model.load_robot("kr270"), (2, 3))
    t = time.perf_counter()
    result = doe.design(robot, sigma=SIGMA, seed=0)
    t_design = time.perf_counter() - t
    print(f"design with c2, c3 unknowns: {result.plan.measurements} measurements, {result.plan.poses} poses, "
          f"rho0 {result.rho0 * 1e3:.3f} um ({t_design:.0f} s)")
    t = time.perf_counter()
    e = evaluate(robot, result.plan, sigma=SIGMA, trials=trials, seed=0)
    ratio = e.mc_rho0 / e.rho0 - 1
    lo, hi = e.mc_ci95
    print(f"Monte Carlo ({trials} trials, compliance drawn with spread 0.01 deg): rho0 {e.mc_rho0 * 1e3:.3f} um, "
          f"95% CI [{lo * 1e3:.3f}, {hi * 1e3:.3f}] um, {ratio:+.1%} against the prediction "
          f"(target within 10%: {'yes' if abs(ratio) <= 0.10 else 'NO'}); failed trials {e.failures} "
          f"({time.perf_counter() - t:.0f} s)")


def table():
    from identify.compare import DEFAULT_MODELS, compare_models, parse_models
    from identify.compare_command import format_table

    kr270, gravity, poses, _ = _setting()
    m, _ = _campaign(gravity, poses, 7, True)
    print("reference case, seed 7:")
    print(format_table(compare_models(parse_models(",".join(DEFAULT_MODELS), kr270), m)))
    m, _ = _campaign(kr270, poses, 7, False)
    print("same poses, no compliance, seed 7:")
    print(format_table(compare_models(parse_models(",".join(DEFAULT_MODELS), kr270), m)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--part", default="all", choices=["honesty", "compare", "design", "table", "all"])
    p.add_argument("--seeds", type=int, default=None, help="100 (honesty), 200 (compare)")
    p.add_argument("--trials", type=int, default=1000)
    args = p.parse_args(argv)
    if args.part in ("honesty", "all"):
        honesty(args.seeds or 100)
    if args.part in ("table", "all"):
        table()
    if args.part in ("compare", "all"):
        compare(args.seeds or 200)
    if args.part in ("design", "all"):
        design(args.trials)
    return 0


if __name__ == "__main__":
    sys.exit(main())
