"""Design at scale: large N, rounding, the streamed certificate, --target-rho0, prior robustness.

The heavy figures (N up to 1e5 on 10^4 candidates, 10^6 candidates, the m = 6 baseline) are in
``benchmarks/design.py``; these are smaller versions of the same claims.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from doe.__main__ import main
from doe.candidate_rows import CandidateRows
from doe.candidates import generate_candidates
from doe.criteria import make_criterion
from doe import information
from doe.information import measurement_rows, plan_rho0
from doe.optimal_design import build_design_space
from doe.plan import read_plan
from doe.relaxation import solve_relaxation, solve_relaxation_streamed
from doe.robustness import ROBUST_EFFICIENCY, PriorGeometries, prior_efficiency
from doe.rounding import efficient_rounding
from model import load_robot
from model.unknowns import Unknowns

DATA = Path(__file__).parent / "data"


def test_large_n_plan_is_within_one_percent_of_its_bound_and_counts_n():
    # Issue 15: the relaxation does not depend on N and the bound scales as 1/sqrt(N); rounding
    # and exchange (no refinement here, so nothing can go below the bound by leaving the
    # candidates) must land within 1% of it. Bug caught: a rounding that gives every noise
    # weight of the relaxed design a measurement, or repeats that do not sum to N.
    N = 100000
    space = build_design_space("kr270", measurements=N, candidates=2000)
    bound, certificate = space.relaxed_rho0(N)
    plan, _, _ = space.plan("test-pose", N, refine=False)
    rho0 = space.rho0(plan)
    assert int(np.sum(plan.repeats)) == N and np.all(plan.repeats >= 1)
    assert rho0 <= 1.01 * bound
    # No exact design on the candidates beats the relaxed optimum (certified to `certificate`).
    assert rho0 >= bound * np.sqrt(certificate) * (1 - 1e-9)
    # The plan's rho0 recomputed from its poses (not from the design's matrices).
    robot = load_robot("kr270")
    again = plan_rho0(robot, plan.q, plan.repeats, Unknowns.build(robot), robot.test_pose[None], 0.01)
    assert again == pytest.approx(rho0, rel=1e-9)


@pytest.mark.parametrize("N", [1, 3, 7, 40, 41, 1000, 123457])
def test_efficient_rounding_is_exact(N):
    # Sum of repeats = N for any N, support sizes above and below N; every support point
    # gets at least one measurement when N allows it; nothing off the support.
    rng = np.random.default_rng(N)
    w = rng.dirichlet(np.ones(40)) * (rng.random(40) > 0.3)
    w /= w.sum()
    n = efficient_rounding(w, N)
    assert n.dtype.kind == "i" and int(n.sum()) == N
    assert np.all(n[w == 0] == 0)
    s = np.count_nonzero(w)
    if N >= s:
        assert np.all(n[w > 0] >= 1)
        # Efficient apportionment: n_i >= ceil((N - s/2) w_i) - 1 >= (N - s) w_i.
        assert np.all(n[w > 0] >= np.floor((N - s) * w[w > 0]))
    else:
        assert np.count_nonzero(n) == N


def _independent_efficiency(F, w, C):
    """Equivalence theorem from scratch: Phi = tr(C^T M^-1 C), d_i = ||F_i M^-1 C||_F^2."""
    M = sum(wi * Fi.T @ Fi for wi, Fi in zip(w, F) if wi > 0)
    G = np.linalg.solve(M, C)
    phi = float(np.trace(C.T @ G))
    d = np.array([np.sum((Fi @ G) ** 2) for Fi in F])
    return phi, phi / d.max()


def test_streamed_certificate_holds_on_every_candidate():
    # Column generation (held subset, rows recomputed in blocks) against the efficiency
    # computed independently over all candidates. Bug caught: a certificate taken over the
    # held subset only (it would overstate the efficiency over all K), or blocks misaligned
    # with their candidates.
    robot = load_robot("kr270")
    unknowns = Unknowns.build(robot)
    q = generate_candidates(robot, 1200, seed=2)
    rows = CandidateRows(robot, unknowns, q, memory=0, block=500, sample=1200)
    assert not rows.held
    crit = make_criterion("test-pose", n_parameters=unknowns.n_parameters, scale=rows.scale,
                          J0=information.test_pose_rows(robot, robot.test_pose, unknowns))
    rd = solve_relaxation_streamed(rows, crit, held=150, add_per_pass=150)
    F = measurement_rows(robot, q, unknowns) * rows.scale
    phi, eff = _independent_efficiency(F, rd.weights, crit.C)
    assert rd.weights.sum() == pytest.approx(1.0) and np.all(rd.weights >= 0)
    assert rd.value == pytest.approx(phi, rel=1e-8)
    assert rd.efficiency == pytest.approx(eff, rel=1e-8)
    assert rd.efficiency >= 0.999 and rd.passes >= 2          # the first held subset was not enough
    # Both certified relaxations bracket the same optimum.
    full = solve_relaxation(F, crit)
    gap = (1 - full.efficiency) + (1 - rd.efficiency) + 1e-9
    assert abs(rd.value - full.value) / full.value <= gap


def test_target_rho0_writes_the_plan_it_reports(tmp_path, capsys):
    # Issue 14: the plan file and design.json are those of the N reported, not of --measurements.
    plan_path, report = tmp_path / "plan.csv", tmp_path / "design.json"
    status = main(["design", "--robot", "planar2r", "--test-pose=-45,20", "--measurements", "2", "--sigma", "1",
                   "--candidates", "400", "--target-rho0", "0.5", "-o", str(plan_path), "--report", str(report)])
    out = capsys.readouterr().out
    assert status == 0
    doc = json.loads(report.read_text())
    robot = load_robot("planar2r")
    plan = read_plan(plan_path, robot)
    N = doc["target"]["measurements"]
    assert "reached with N = 6" in out and N == 6
    assert plan.measurements == doc["measurements"] == N
    again = plan_rho0(robot, plan.q, plan.repeats, Unknowns.build(robot), [[-45.0, 20.0]], 1.0)
    assert again == pytest.approx(doc["rho0"], rel=1e-5) and doc["rho0"] <= 0.5
    assert doc["bound"] == pytest.approx(np.sqrt(2 / N) * np.sqrt((1 + np.sin(np.radians(20))) / 2), rel=1e-3)


def test_prior_robustness_rejects_a_plan_whose_prediction_fails_away_from_nominal():
    # Two 6 x 3 kr270 plans (joint margin 0): the fragile one is what refinement finds when it
    # accepts by the nominal value alone (3.54 um predicted, condition 1e9); the designed one
    # keeps its prediction at the prior geometries. Bug caught: refinement accepting a plan by
    # its nominal rho0 (or the test evaluating every geometry at nominal, which passes both).
    from doe.evaluate import evaluate

    robot = load_robot("kr270")
    unknowns = Unknowns.build(robot)
    fragile = read_plan(DATA / "kr270_m6_fragile_plan.csv", robot)
    designed = read_plan(DATA / "kr270_m6_designed_plan.csv", robot)
    F = measurement_rows(robot, np.concatenate([fragile.q, designed.q]), unknowns)
    from doe.relaxation import column_scale

    scale = column_scale(F)
    crit = make_criterion("test-pose", n_parameters=unknowns.n_parameters, scale=scale,
                          J0=information.test_pose_rows(robot, robot.test_pose, unknowns))
    prior = PriorGeometries(robot)
    e_fragile = prior_efficiency(prior, unknowns, fragile.q, fragile.repeats, crit, scale)
    e_designed = prior_efficiency(prior, unknowns, designed.q, designed.repeats, crit, scale)
    assert e_designed >= ROBUST_EFFICIENCY > 0.5 > e_fragile
    # Independent check by simulated calibrations at geometries drawn from the same prior
    # (doe evaluate's Monte Carlo, another seed). If the fragile prediction held, (mc/pred)^2
    # * 3T would be ~chi2(3T = 60): P(mc > 2 pred) = P(chi2(60) > 240) < 1e-20; its prior
    # efficiency says rho0 ~ 1/sqrt(e) ~ 6x the prediction there, so mc < 2 pred is as unlikely.
    ev = evaluate(robot, fragile, trials=20, seed=5)
    assert ev.mc_rho0 > 2.0 * ev.rho0


def test_more_measurements_than_designed_is_refused_with_a_reason(tmp_path, capsys):
    # Issue 13: huge N runs fast or is refused with a reason (one line, exit 2, nothing written).
    plan_path = tmp_path / "plan.csv"
    status = main(["design", "--measurements", "2000000", "-o", str(plan_path), "--report",
                   str(tmp_path / "design.json")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "--measurements 2000000: at most 1000000" in err and "1/sqrt(N)" in err
    assert not plan_path.exists()
