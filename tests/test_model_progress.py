"""The shared progress helper (issue 12) and the robot skeleton the plan figures draw."""

import io

import numpy as np

from model import load_robot
from model.progress import Progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_draws_on_a_terminal_and_blanks_its_line_at_the_end():
    out = _Terminal()
    with Progress(5, "Monte Carlo", unit="trials", stream=out, rate=1e9) as bar:
        for k in range(5):
            bar.update(k + 1)
    text = out.getvalue()
    frames = text.split("\r")
    assert "Monte Carlo [" in frames[1] and "1/5 trials" in frames[1]
    assert any("5/5 trials" in f and "#" * 30 in f for f in frames)
    assert frames[-1] == "" and frames[-2].strip() == ""     # the line is blanked, no newline left
    assert "\n" not in text


def test_progress_is_quiet_off_terminal_and_shows_stages_on_one():
    quiet = io.StringIO()
    p = Progress(label="doe design", stream=quiet)
    p.stage("relaxed design")
    p.close()
    assert quiet.getvalue() == ""
    loud = _Terminal()
    p = Progress(label="doe design", stream=loud)
    p.stage("relaxed design")
    p.stage("comparison plans")                            # a stage is drawn at once, whatever the rate
    assert "doe design: relaxed design ..." in loud.getvalue()
    assert "doe design: comparison plans ..." in loud.getvalue()


def test_joint_origins_are_the_skeleton_of_the_chain():
    # Mathematics of a serial chain: the origin of joint j's frame depends on q1..q(j-1) only, and
    # the distance between consecutive origins is a constant of the geometry. A bug that records the
    # frame after the joint element, or mixes configurations, breaks one of the two.
    robot = load_robot("kr270")
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_limits.T
    q = lo + (hi - lo) * rng.random((8, robot.n_joints))
    o = robot.joint_origins(q)
    assert o.shape == (8, robot.n_joints, 3)
    for j in range(robot.n_joints):
        moved = q.copy()
        moved[:, j:] = lo[j:] + (hi[j:] - lo[j:]) * rng.random((8, robot.n_joints - j))
        np.testing.assert_allclose(robot.joint_origins(moved)[:, :j + 1], o[:, :j + 1], atol=1e-9)
    gaps = np.linalg.norm(np.diff(o, axis=1), axis=2)
    np.testing.assert_allclose(gaps, np.broadcast_to(gaps[0], gaps.shape), atol=1e-9)
    np.testing.assert_allclose(gaps[0][:3], [350.0, 1150.0, np.hypot(1200.0, 41.0)], atol=1e-9)


def test_identify_compare_reports_each_model_and_fold_on_a_terminal():
    from doe.simulate import simulate
    from identify.compare import compare_models, parse_models

    robot = load_robot("planar2r")
    q = np.array([[10.0, 30.0], [100.0, -60.0], [-150.0, 120.0]])
    m, _ = simulate(robot, q, rng=np.random.default_rng(0), sigma=0.01)
    out = _Terminal()
    with Progress(3, "identify compare", unit="folds", stream=out, rate=1e9) as progress:
        compare_models(parse_models("geometric,harmonic1", robot), m, folds=3, progress=progress)
    text = out.getvalue()
    assert "identify compare: model geometric (1 of 2) ..." in text
    assert "identify compare: model harmonic1 (2 of 2) ..." in text
    assert "3/3 folds" in text                      # geometric's three training fits counted
