"""Candidate poses: quasi-random, feasible, seeded; the user's candidate CSV."""

import numpy as np
import pytest

from doe.candidates import feasible, generate_candidates, read_candidates
from model import load_robot
from model.errors import DataFileError, UserError


@pytest.fixture(scope="module")
def kr270():
    return load_robot("kr270")


def test_generated_candidates_are_feasible_and_exactly_k(kr270):
    q = generate_candidates(kr270, 3000, seed=0)
    assert q.shape == (3000, 6)
    assert np.all(kr270.within_limits(q))
    p = kr270.positions(q)                                   # (K, 3 points, 3)
    lo, hi = kr270.workcell
    assert np.all((p >= lo) & (p <= hi))
    # Quasi-random: every joint range is covered (> 95 % of it, at both ends).
    lim = kr270.joint_limits
    span = (q.max(axis=0) - q.min(axis=0)) / (lim[:, 1] - lim[:, 0])
    assert np.all(span > 0.95)


def test_box_actually_removes_poses(kr270):
    # Without the box every quasi-random pose would be kept; with it, some fraction is not.
    free = kr270.replace(workcell=None)
    q = generate_candidates(free, 2000, seed=0)
    assert np.all(feasible(free, q))
    assert 0.2 < np.mean(kr270.within_workcell(q)) < 0.95


def test_candidates_are_seeded(kr270):
    a = generate_candidates(kr270, 500, seed=7)
    b = generate_candidates(kr270, 500, seed=7)
    c = generate_candidates(kr270, 500, seed=8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_sobol_is_more_uniform_than_random(kr270):
    # Discrepancy of the (unit-cube) joint samples: quasi-random beats pseudo-random.
    from scipy.stats import qmc

    free = kr270.replace(workcell=None)
    lim = free.joint_limits
    q = generate_candidates(free, 1024, seed=0)
    u = (q - lim[:, 0]) / (lim[:, 1] - lim[:, 0])
    r = np.random.default_rng(0).random((1024, 6))
    assert qmc.discrepancy(u) < qmc.discrepancy(r)


def test_planar_without_box_and_bad_count():
    planar = load_robot("planar2r")
    assert generate_candidates(planar, 10, seed=0).shape == (10, 2)
    with pytest.raises(UserError, match="positive number"):
        generate_candidates(planar, 0)


def test_impossible_box_is_a_user_error(kr270):
    tiny = kr270.replace(workcell=(np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])))
    with pytest.raises(UserError, match="work-cell box"):
        generate_candidates(tiny, 10, seed=0, max_draws=5000)


def write(tmp_path, text, name="cand.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_read_candidates_accepts_extra_columns_and_comments(tmp_path, kr270):
    q = generate_candidates(kr270, 3, seed=1)
    lines = ["# my poses", "pose,q1,q2,q3,q4,q5,q6,repeats"]
    lines += [f"{i},{','.join(f'{v:.9f}' for v in row)},1" for i, row in enumerate(q, 1)]
    got = read_candidates(write(tmp_path, "\n".join(lines) + "\n"), kr270)
    assert np.allclose(got, q, atol=1e-8)


@pytest.mark.parametrize("text, match", [
    ("q1,q2,q3,q4,q5\n0,0,0,0,0\n", r"lacks column\(s\) q6"),
    ("q1,q2,q3,q4,q5,q6,q7\n0,-90,90,0,0,0,0\n", r"q7: robot kr270 has only 6 joints"),
    ("q1,q2,q3,q4,q5,q6\n0,-90,90,0,nan,0\n", r":2: joint values must be finite"),
    ("q1,q2,q3,q4,q5,q6\n0,-90,90,0,abc,0\n", r":2: joint values must be numbers"),
    ("q1,q2,q3,q4,q5,q6\n0,-90,90,0,0,0\n0,10,90,0,0,0\n", r":3: q2 = 10 is outside the joint limits"),
    ("q1,q2,q3,q4,q5,q6\n0,-90,90,0,0\n", r":2: expected 6 cells"),
    ("q1,q2,q3,q4,q5,q6\n", "no candidate pose"),
    ("", "empty candidates file"),
])
def test_read_candidates_errors_name_file_and_line(tmp_path, kr270, text, match):
    path = write(tmp_path, text)
    with pytest.raises(DataFileError, match=match) as info:
        read_candidates(path, kr270)
    assert str(path) in str(info.value)


def test_read_candidates_rejects_pose_outside_the_box(tmp_path, kr270):
    # All joints at zero: the arm stretched along x, the tool near x = 2980 mm > 1800 mm.
    pose = np.zeros((1, 6))
    assert kr270.within_limits(pose)[0] and not kr270.within_workcell(pose)[0]
    path = write(tmp_path, "q1,q2,q3,q4,q5,q6\n" + ",".join(map(str, pose[0])) + "\n")
    with pytest.raises(DataFileError, match=r":2: .*outside the work-cell box"):
        read_candidates(path, kr270)


def test_missing_candidates_file(tmp_path, kr270):
    with pytest.raises(DataFileError, match="no such candidates file"):
        read_candidates(tmp_path / "nope.csv", kr270)
