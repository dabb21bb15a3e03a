"""The paper's figures next to ours: Table 2, Fig. 7, Table 3 (kr270), Table 9.

    python benchmarks/paper.py                 # everything (several minutes)
    python benchmarks/paper.py --only table2,fig7 --trials 2000

Table 2 and Fig. 7 are the planar arm of Section 6.2 (eqs. 36-42); Table 3
is redone for the KR-270 with ``doe.design``; Table 9 identifies simulated
KR-270 data (sigma 0.1 mm, true deviations = the paper's Table 8 values).
"""

import argparse
import sys
import time

import numpy as np

import model
from doe.evaluate import ProgressBar, evaluate
from doe.information import plan_rho0
from doe.plan import Plan
from model.unknowns import Unknowns

SECTIONS = ("table2", "fig7", "table3", "table9")

# Table 2 of the paper: q20 [deg], rho0^2/rho_c^2, "accuracy improvement" [%].
PAPER_TABLE2 = {0: (0.5, 41), 30: (0.75, 15), 60: (0.83, 10), 90: (1.0, 0), 120: (0.83, 10),
                150: (0.75, 15), 180: (0.5, 41)}

# Table 8 of the paper: identified deviations of the KR-270 [mm or deg].
PAPER_TABLE8 = {"px1": -0.353, "py1": 0.426, "phix1": 0.015, "dq2": -0.007, "px2": 0.458,
                "phix2": 0.022, "phiz2": -0.023, "dq3": -0.023, "px3": -0.214, "pz3": -0.508,
                "phiz3": -0.011, "dq4": 0.001, "py4": -0.167, "pz4": -0.018, "phiz4": 0.025,
                "dq5": -0.011, "pz5": 0.016, "phiz5": -0.008}

# Table 9 of the paper [mm]: (before, after) per criterion.
PAPER_TABLE9 = {("coordinate", "max"): (1.25, 0.32), ("coordinate", "rms"): (0.54, 0.10),
                ("distance", "max"): (1.31, 0.39), ("distance", "rms"): (0.94, 0.17)}

# Table 3 of the paper [mm] (a 6-dof manipulator, N = k m measurements, m distinct poses).
PAPER_TABLE3 = {(3, 3): 0.0637, (4, 4): 0.0521, (6, 3): 0.0450, (6, 6): 0.0426,
                (12, 3): 0.0319, (12, 4): 0.0301, (12, 6): 0.0301, (12, 12): 0.0301}


def eq40(q2_deg, q20_deg, sigma):
    r"""Eq. 40: :math:`\rho_0^2 = 2\sigma^2 (m - \cos q_{20}\sum\cos q_{2i}) / (m^2 - (\sum\cos q_{2i})^2)` [mm]."""
    c = np.cos(np.radians(np.asarray(q2_deg, float)))
    m, s = c.size, c.sum()
    return float(np.sqrt(2 * sigma ** 2 * (m - np.cos(np.radians(q20_deg)) * s) / (m * m - s * s)))


def eq41(q20_deg, sigma, m):
    r"""Eq. 41: :math:`\rho_{0,min}^2 = \sigma^2/m \cdot \cos^2 q_{20} / (1 - |\sin q_{20}|)` [mm].

    Evaluated as the identical :math:`\sigma^2/m \cdot (1 + |\sin q_{20}|)`, finite at 90 deg.
    """
    return float(np.sqrt(sigma ** 2 / m * (1.0 + abs(np.sin(np.radians(q20_deg))))))


def table2():
    print("Table 2: planar arm, optimal test-pose plan (eq. 41) vs D-optimal rho_c^2 = 2 sigma^2/m")
    print("  rho0^2/rho_c^2 = (1 + |sin q20|)/2;  improvement = rho_c/rho0 - 1")
    robot = model.load_robot("planar2r")
    unknowns = Unknowns.build(robot)
    print(f"  {'q20':>5} | {'eq.41':>7} {'plan':>7} {'paper':>6} | {'improv.':>8} {'paper':>6} | eq.42 plan q2")
    for q20, (paper_ratio, paper_impr) in PAPER_TABLE2.items():
        ratio = eq41(q20, 1.0, 2) ** 2 / 1.0          # rho_c^2 = 2 sigma^2 / m = 1 for sigma 1, m 2
        impr = 1.0 / np.sqrt(ratio) - 1.0
        # The plan of eq. 42 for m = 2, evaluated with SPEC's exact rho0.
        q = np.radians(q20)
        target = (1 - abs(np.sin(q))) / np.cos(q) if not np.isclose(np.cos(q), 0) else 0.0
        if abs(target) < 1 - 1e-9:
            q2 = np.degrees(np.arccos(target))
            plan_q = np.array([[0.0, -q2], [0.0, q2]])
            exact = plan_rho0(robot, plan_q, [1, 1], unknowns, np.array([[0.0, q20]]), 1.0) ** 2
            plan_text, exact_text = f"+-{q2:.3f}", f"{exact:7.4f}"
        else:
            plan_text, exact_text = "degenerate (limit)", f"{'-':>7}"
        print(f"  {q20:5d} | {ratio:7.4f} {exact_text} {paper_ratio:6.2f} | {impr:8.1%} {paper_impr:5d}% | {plan_text}")
    print("  Note: at q20 = 60 and 120 deg eq. 41 gives 0.933 (improvement 3.5%); the paper prints 0.83 (10%).")
    print()


def fig7(trials):
    print(f"Fig. 7: planar arm, q0 = (-45, 20) deg, sigma = 1 mm, m = 2, {trials} Monte-Carlo trials")
    print("  (simulate -> identify -> compensate at q0 -> TCP distance with the true robot)")
    robot = model.load_robot("planar2r")
    plans = {"random (0, +-10)": 10.0, "D-optimal (0, +-90)": 90.0, "proposed (0, +-46)": 46.0}
    results = {}
    for name, q2 in plans.items():
        plan = Plan(np.array([[0.0, -q2], [0.0, q2]]), np.array([1, 1]))
        res = evaluate(robot, plan, sigma=1.0, trials=trials, seed=7,
                       progress=ProgressBar(trials, label=f"  {name:20s}"))
        e100 = np.sqrt(np.mean(res.errors[:100] ** 2))
        results[name] = (eq40([-q2, q2], 20.0, 1.0), res.rho0, res.mc_rho0, res.mc_ci95, e100, res.time_s)
    print(f"  {'plan':22s} {'eq.40':>8} {'SPEC rho0':>10} {'MC rho0':>8} {'95% CI':>17} {'MC/eq40':>8} {'first 100':>9}")
    for name, (e40, r0, mc, ci, e100, ts) in results.items():
        print(f"  {name:22s} {e40:8.4f} {r0:10.4f} {mc:8.4f} [{ci[0]:.4f}, {ci[1]:.4f}] {mc / e40 - 1:+8.2%} "
              f"{e100:9.4f}   ({ts:.1f} s)")
    prop = results["proposed (0, +-46)"]
    for other, paper in (("random (0, +-10)", 48), ("D-optimal (0, +-90)", 18)):
        o = results[other]
        print(f"  proposed vs {other:20s}: 1 - rho/rho = eq.40 {1 - prop[0] / o[0]:.1%}, "
              f"MC {1 - prop[2] / o[2]:.1%} (first 100 trials {1 - prop[4] / o[4]:.1%}); paper (100 trials) {paper}%")
    print()


def table3(seed=0):
    import doe

    print("Table 3-style: KR-270 at the paper's test pose (all 18 parameters, station and tool unknown,")
    print("  sigma 0.01 mm): rho0 [um] of doe.design plans with N measurements over m distinct poses")
    print("  (repeats differing by at most one), the relaxed bound, and the seconds per plan")
    robot = model.load_robot("kr270")
    Ns, ms = (6, 12, 18, 36), (5, 6, 9, 12, 18)
    t = time.perf_counter()
    base = doe.design(robot, measurements=max(Ns), seed=seed, random_plans=1)
    space = base.context
    print(f"  candidate space and relaxation built in {time.perf_counter() - t:.1f} s; "
          f"fewest distinct poses m = {space.m_min}")
    header = " ".join(f"{'m = ' + str(m):>14}" for m in ms) + f" {'m free':>14} {'bound':>7}"
    print(f"  {'N':>4} | {header}")
    for N in Ns:
        row = []
        for m in list(ms) + [None]:
            if m is not None and (m > N or m < space.m_min):
                row.append(" " * 14)
                continue
            t = time.perf_counter()
            plan, _, _ = space.plan("test-pose", N, m)
            rho0 = space.rho0(plan.q, plan.repeats)
            value = f"{rho0 * 1e3:6.3f}" if np.isfinite(rho0) else "singular"
            label = value + (f" m={plan.poses:<2d}" if m is None else f" {time.perf_counter() - t:4.1f}s")
            row.append(f"{label:>14}")
        bound, _ = space.relaxed_rho0(N)
        print(f"  {N:4d} | " + " ".join(row) + f" {bound * 1e3:7.3f}")
    print("  paper (another 6-dof arm, 9 parameters): N = 12 gives 31.9 um with 3 x 4 and 30.1 um with")
    print("  4 x 3, 6 x 2 and 12 x 1: repeating a few optimal poses costs a few percent at most")
    print()


def table9(seed=0):
    import doe
    import identify
    from doe.simulate import simulate
    from identify.report import result_document

    print("Table 9-style: simulated KR-270 data, sigma 0.1 mm, true deviations = the paper's Table 8,")
    print("  18 measurements of the designed plan, two tracker stations; residuals [mm]")
    robot = model.load_robot("kr270")
    plan = doe.design(robot, measurements=18, seed=seed).plan
    measurements, truth = simulate(robot, plan, rng=np.random.default_rng(seed), sigma=0.1,
                                   deviations=PAPER_TABLE8, stations=2)
    result = identify.identify(robot, measurements)
    doc = result_document(result, robot)
    res = doc["residuals"]
    print(f"  {'criterion':18s} {'before':>8} {'after':>8} {'factor':>7} | {'paper before':>12} {'after':>6} {'factor':>7}")
    for (kind, stat), (pb, pa) in PAPER_TABLE9.items():
        b, a = res["before"][kind][stat], res["after"][kind][stat]
        print(f"  {kind + ' ' + stat:18s} {b:8.3f} {a:8.3f} {b / a:7.1f} | {pb:12.2f} {pa:6.2f} {pb / pa:7.1f}")
    err = max(abs(p["deviation"] - PAPER_TABLE8[p["name"]]) / p["std"] for p in doc["parameters"])
    print(f"  identified deviations within {err:.1f} std of the truth; sigma estimated {doc['sigma']:.4f} mm")
    print()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated subset of {','.join(SECTIONS)}")
    p.add_argument("--trials", type=int, default=10000, help="Monte-Carlo trials per plan of Fig. 7 (default 10000)")
    args = p.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    for s in only:
        if s not in SECTIONS:
            p.error(f"unknown section {s!r}; choose from {', '.join(SECTIONS)}")
    if "table2" in only:
        table2()
    if "fig7" in only:
        fig7(args.trials)
    if "table3" in only:
        table3()
    if "table9" in only:
        table9()
    return 0


if __name__ == "__main__":
    sys.exit(main())
