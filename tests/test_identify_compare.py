"""``identify compare``: the one-standard-error rule, skipped models, the command and its files.

The 200-seed rate of choosing ``geometric`` on data without compliance is in
benchmarks/nongeometric.py (too slow for the suite).
"""

import json

import numpy as np
import pytest

import model
from doe.candidates import generate_candidates
from doe.simulate import simulate
from identify.__main__ import main
from identify.compare import ModelScore, compare_models, one_standard_error_choice, parse_models
from identify.measurements import measurements_to_csv
from model.nongeometric import with_terms


def _score(name, unknowns, cv, se):
    return ModelScore(name, unknowns=unknowns, fit_rms=cv, cv_rms=cv, cv_max=cv, cv_se=se)


def test_one_standard_error_rule():
    # Lowest CV 0.0170 +- 0.0010: models within 0.0180 qualify, the one with fewest unknowns wins.
    scores = [_score("geometric", 33, 0.0179, 0.0010), _score("gravity", 35, 0.0170, 0.0010),
              _score("harmonic1", 45, 0.0175, 0.0005)]
    assert one_standard_error_choice(scores) == 0
    scores[0] = _score("geometric", 33, 0.0181, 0.0001)      # just outside: the next simplest within
    assert one_standard_error_choice(scores) == 1
    scores[1].skipped = "not identifiable in a training fold"  # skipped models never count
    assert one_standard_error_choice(scores) == 2


def test_model_names_and_the_planar_robot_without_gravity():
    kr270 = model.load_robot("kr270")
    specs = {s.name: s for s in parse_models("geometric,gravity,harmonic1,gravity+harmonic1,harmonic2", kr270)}
    assert specs["geometric"].robot.nongeometric is None
    assert specs["gravity"].robot.nongeometric_parameter_names == ("c2", "c3")
    assert len(specs["harmonic1"].robot.nongeometric_parameter_names) == 12
    assert len(specs["harmonic2"].robot.nongeometric_parameter_names) == 24
    assert specs["gravity+harmonic1"].robot.nongeometric_parameter_names[:2] == ("c2", "c3")
    planar = parse_models("geometric,gravity", model.load_robot("planar2r"))
    assert planar[1].robot is None and "no joint of planar2r has a gravity torque" in planar[1].reason
    with pytest.raises(model.UserError, match="unknown model"):
        parse_models("geometric,springs", kr270)


def test_model_unidentifiable_in_a_training_fold_is_skipped_with_the_reason():
    # planar2r, 3 poses: harmonic1 (6 unknowns) is identified by all 6 planar equations but not by
    # the 4 of a 2-pose training fold; geometric (px1, px2) is.
    robot = model.load_robot("planar2r")
    q = np.array([[10.0, 30.0], [100.0, -60.0], [-150.0, 120.0]])
    m, _ = simulate(robot, q, rng=np.random.default_rng(0), sigma=0.01)
    result = compare_models(parse_models("geometric,gravity,harmonic1", robot), m, folds=3)
    by_name = {s.name: s for s in result.models}
    assert result.best == "geometric" and by_name["geometric"].cv_rms is not None
    assert "no joint of planar2r" in by_name["gravity"].skipped
    assert "training fold" in by_name["harmonic1"].skipped


def test_compare_command_picks_gravity_on_the_reference_case(tmp_path, capsys):
    # kr270 with c2 = c3 = 0.3734 deg/kN·m (0.5 mm TCP deflection), 30 poses, noise 0.01 mm: the
    # geometric model's CV error is ~7x the noise, far beyond one standard error (~5 %).
    kr270 = model.load_robot("kr270")
    gravity = with_terms(kr270, (2, 3))
    q = generate_candidates(kr270, 400, seed=3)
    q = q[np.random.default_rng(1).choice(len(q), 30, replace=False)]
    m, _ = simulate(gravity, q, rng=np.random.default_rng(4), sigma=0.01,
                    deviations={"c2": 0.3734, "c3": 0.3734})
    meas = tmp_path / "meas.csv"
    meas.write_text(measurements_to_csv(m))
    out, robot_file = tmp_path / "compare.json", tmp_path / "best.toml"
    assert main(["compare", str(meas), "--robot", "kr270", "--models", "geometric,gravity", "--cv", "3",
                 "-o", str(out), "--write-robot", str(robot_file)]) == 0
    table = capsys.readouterr().out
    assert "<- chosen" in table.splitlines()[2] and table.splitlines()[2].startswith("gravity")
    report = json.loads(out.read_text())
    assert report["cv_folds"] == 3
    assert [(r["name"], r["unknowns"], r["best"]) for r in report["models"]] == [
        ("geometric", 33, False), ("gravity", 35, True)]
    geometric, grav = report["models"]
    assert geometric["cv_rms"] > 3 * grav["cv_rms"] and grav["cv_rms"] < 0.025
    assert set(geometric) >= {"name", "unknowns", "fit_rms", "cv_rms", "cv_max", "best"}
    again = model.load_robot(str(robot_file))
    assert again.nongeometric_parameter_names == ("c2", "c3")
    # A user mistake: one line, exit 2, no file.
    assert main(["compare", str(meas), "--cv", "1", "-o", str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "x.json").exists()


def test_without_compliance_compare_keeps_the_geometric_model():
    # 8 campaigns without compliance (30 poses, noise 0.01 mm, 3 folds). If compare chooses
    # geometric with probability >= 0.9 (the benchmark measures it over 200 seeds with the
    # default models and folds), 3 or fewer of 8 happens with probability <= 4.3e-4 (binomial):
    # the test requires 4. Catches a rule that takes the lowest CV (about half the time gravity
    # fits the noise slightly better) or a standard error computed too small.
    kr270 = model.load_robot("kr270")
    q = generate_candidates(kr270, 400, seed=3)
    q = q[np.random.default_rng(2).choice(len(q), 30, replace=False)]
    specs = parse_models("geometric,gravity", kr270)
    picks = [compare_models(specs, simulate(kr270, q, rng=np.random.default_rng(seed), sigma=0.01)[0],
                            folds=3).best for seed in range(8)]
    assert picks.count("geometric") >= 4, picks
