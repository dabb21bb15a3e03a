"""Design feasibility (SPEC, Design feasibility): margins, keep-out boxes with link capsules,
tracker visibility; each checked against geometry computed here, not by doe.feasibility."""

import numpy as np
import pytest

import doe
from doe.__main__ import main
from doe.feasibility import Feasibility, segment_box_distance, segment_segment_distance
from doe.optimal_design import build_design_space
from doe.plan import plan_to_csv, read_plan
from doe.refinement import refine_poses
from doe.simulate import simulate
from model import load_robot

TRACKER = np.array([3000.0, 0.0, 1000.0])     # 3 m in front of the kr270, 1 m up


@pytest.fixture(scope="module")
def kr270n():
    # The reflectors' axes along the tool axis (x of F, the axis of joint 6).
    return load_robot("kr270").replace(normals=np.tile([1.0, 0.0, 0.0], (3, 1)))


# ---------------------------------------------------------------- independent geometry
def _box_distance(p, lo, hi):
    """Euclidean distance of points p (..., 3) from the box (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=-1)


def _sampled_segment(a, b, n=2001):
    t = np.linspace(0.0, 1.0, n)
    return a[..., None, :] + t[:, None] * (b - a)[..., None, :]


def _skeleton(robot, q):
    """Joint origins by forward kinematics of the chain prefix (one element at a time, 4x4 matrices)."""
    out = []
    for qi in np.atleast_2d(q):
        T = np.eye(4)
        origins = []
        for e in robot.chain:
            if e.joint is not None:
                origins.append(T[:3, 3].copy())
            v = e.value + (e.direction * qi[e.joint - 1] if e.joint is not None else 0.0)
            a = "xyz".index(e.transform[1])
            M = np.eye(4)
            if e.transform[0] == "T":
                M[a, 3] = v
            else:
                c, s = np.cos(np.radians(v)), np.sin(np.radians(v))
                i, j = (a + 1) % 3, (a + 2) % 3
                M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
            T = T @ M
        origins.append(T[:3, 3].copy())
        out.append(origins)
    return np.array(out)                                          # (K, n_joints + 1, 3)


def _point_segment(x, a, b):
    """Distance of points x from segments [a, b] (broadcast), by the clamped projection."""
    d = b - a
    t = np.clip(np.sum((x - a) * d, axis=-1) / np.maximum(np.sum(d * d, axis=-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(x - a - t[..., None] * d, axis=-1)


def _segments_gap(a, b, c, d):
    """Distance between segments: the smaller of the four endpoint-to-segment distances and, when
    the lines' closest points fall inside both segments, their distance (a different route from
    the clamped closest points of doe.feasibility)."""
    u, v, w = b - a, d - c, a - c
    A, B, C = np.sum(u * u, -1), np.sum(u * v, -1), np.sum(v * v, -1)
    D, E = np.sum(u * w, -1), np.sum(v * w, -1)
    den = A * C - B * B
    ok = den > 1e-9 * np.maximum(A * C, 1e-300)
    s = np.where(ok, (B * E - C * D) / np.where(ok, den, 1.0), -1.0)
    t = np.where(ok, (A * E - B * D) / np.where(ok, den, 1.0), -1.0)
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    interior = np.linalg.norm(w + s[..., None] * u - t[..., None] * v, axis=-1)
    ends = np.minimum(np.minimum(_point_segment(a, c, d), _point_segment(b, c, d)),
                      np.minimum(_point_segment(c, a, b), _point_segment(d, a, b)))
    return np.where(inside, np.minimum(interior, ends), ends)


def _visible_here(robot, q, tracker, radius, acceptance_deg):
    """Incidence and line of sight computed here: bool (K, n_points)."""
    p = robot.positions(q)
    R, _ = robot.flange_pose(q)
    n = np.einsum("kab,jb->kja", R, robot.normals)
    d = tracker - p
    cos = np.sum(n * d, axis=-1) / np.linalg.norm(d, axis=-1)
    ok = cos >= np.cos(np.radians(acceptance_deg))
    o = _skeleton(robot, q)
    c = np.broadcast_to(tracker, p.shape)
    for link in range(1, robot.n_joints - 2):                      # joint 2 -> ... -> joint n-1
        gap = _segments_gap(p, c, o[:, None, link], o[:, None, link + 1])
        ok &= gap >= radius
    return ok


# ---------------------------------------------------------------- distance primitives
def test_distances_against_sampling():
    # A plausible bug caught: a wrong clamp in the closest-point formulas (distance too large
    # for crossing or parallel segments) or a ternary search on a non-convex function.
    rng = np.random.default_rng(3)
    a, b, c, d = (rng.uniform(-100, 100, (400, 3)) for _ in range(4))
    b[:20] = a[:20]                              # degenerate segments (points)
    d[10:30] = c[10:30] + 0.5 * (b[10:30] - a[10:30])   # parallel ones
    got = segment_segment_distance(a, b, c, d)
    assert np.allclose(got, _segments_gap(a, b, c, d), rtol=0, atol=1e-9)
    sa, sc = _sampled_segment(a[:40], b[:40], 201), _sampled_segment(c[:40], d[:40], 201)
    brute = np.min(np.linalg.norm(sa[:, :, None] - sc[:, None], axis=-1), axis=(1, 2))
    spacing = (np.linalg.norm(b - a, axis=1) + np.linalg.norm(d - c, axis=1))[:40] / 200
    assert np.all(got[:40] <= brute + 1e-9) and np.all(got[:40] >= brute - spacing)
    lo, hi = np.array([-20.0, -30.0, -10.0]), np.array([25.0, 10.0, 40.0])
    sa = _sampled_segment(a, b, 2001)
    brute = np.min(_box_distance(sa, lo, hi), axis=1)
    got = np.maximum(segment_box_distance(a, b, lo, hi), 0.0)
    assert np.all(got <= brute + 1e-9) and np.all(got >= brute - np.linalg.norm(b - a, axis=1) / 2000)


# ---------------------------------------------------------------- margins and keep-out
def _assert_clear(robot, q, boxes, radius):
    p = robot.positions(q)
    o = _skeleton(robot, q)
    for lo, hi in boxes:
        assert np.all(_box_distance(p, lo, hi) > 0.0)
        for link in range(1, robot.n_joints):                      # joint 2 -> ... -> flange
            seg = _sampled_segment(o[:, link], o[:, link + 1], 2001)
            assert np.all(_box_distance(seg, lo, hi) >= radius - 1e-6)


def test_keep_out_box_on_the_unconstrained_optimum_is_avoided():
    planar = load_robot("planar2r")
    kw = dict(test_poses=[[-45.0, 20.0]], measurements=4, candidates=200, random_plans=5)
    free = doe.design(planar, **kw)
    # A box around the second link's middle at the first pose of the unconstrained plan.
    o = _skeleton(planar, free.plan.q[:1])[0]
    centre = (o[1] + o[2]) / 2.0
    box = (centre - [60.0, 60.0, 60.0], centre + [60.0, 60.0, 60.0])
    robot = planar.replace(keep_out=(box,))
    with pytest.raises(AssertionError):
        _assert_clear(robot, free.plan.q, [box], robot.link_radius)     # the old plan enters it
    new = doe.design(robot, **kw)
    _assert_clear(robot, new.plan.q, [box], robot.link_radius)
    lim = planar.joint_limits
    for plan in (free.plan, new.plan, new.d_optimal_plan):
        assert np.all(plan.q >= lim[:, 0] + 2.0 - 1e-9) and np.all(plan.q <= lim[:, 1] - 2.0 + 1e-9)
    assert new.rho0 >= free.rho0 * (1 - 1e-9) or new.rho0 < free.bound   # a constraint costs, or ties


def test_refinement_keeps_keep_out_and_margins(kr270n):
    # A floor 400 mm above the base plane and a pillar; joint margin 5 deg, work-cell margin 50 mm.
    boxes = ((np.array([-3000.0, -3000.0, -1000.0]), np.array([3000.0, 3000.0, 400.0])),
             (np.array([800.0, -1500.0, 0.0]), np.array([1200.0, -1100.0, 3000.0])))
    robot = kr270n.replace(keep_out=boxes)
    f = Feasibility.build(robot, joint_margin=5.0, workcell_margin=50.0)
    space = build_design_space(robot, candidates=150, measurements=12, feasibility=f)
    ex = space.exact("test-pose", 12)
    rp = refine_poses(robot, space.unknowns, space.q[ex.indices], ex.repeats, space.criterion("test-pose"),
                      space.scale, feasibility=f, max_iterations=8)
    assert rp.accepted and rp.value < rp.start_value
    for q in (space.q, rp.q):
        _assert_clear(robot, q, boxes, robot.link_radius)
        lim = robot.joint_limits
        assert np.all(q >= lim[:, 0] + 5.0 - 1e-9) and np.all(q <= lim[:, 1] - 5.0 + 1e-9)
        lo, hi = robot.workcell
        p = robot.positions(q)
        assert np.all((p >= lo + 50.0 - 1e-9) & (p <= hi - 50.0 + 1e-9))


# ---------------------------------------------------------------- visibility
@pytest.fixture(scope="module")
def tracked(kr270n):
    f = Feasibility.build(kr270n, trackers=[TRACKER, [0.0, -3000.0, 1000.0]])
    space = build_design_space(kr270n, candidates=200, measurements=12, feasibility=f)
    plan, _, _ = space.plan("test-pose", 12, refine=False)
    return f, space, plan


def test_points_marked_visible_are_visible(kr270n, tracked):
    # A plausible bug caught: the cone tested against the direction from the tracker (sign), the
    # flange rotation transposed, or the wrong links tested for the line of sight.
    f, space, plan = tracked
    for s, sid in enumerate(f.station_ids):
        mine = np.array([st == sid for st in plan.stations])
        if not np.any(mine):
            continue
        here = _visible_here(kr270n, plan.q[mine], f.trackers[s], kr270n.link_radius, kr270n.acceptance_deg)
        assert np.array_equal(here, plan.points[mine])
    assert np.all(plan.points.any(axis=1))
    # Candidates as well: every (pose, station) pair's points, on a sample.
    idx = np.random.default_rng(0).choice(space.K, 40, replace=False)
    for s in range(2):
        k = idx[space.station[idx] == s]
        assert np.array_equal(_visible_here(kr270n, space.q[k], f.trackers[s], 50.0, 30.0), space.visible[k])


def test_plan_file_and_simulated_data_carry_exactly_the_visible_points(kr270n, tracked, tmp_path):
    _, _, plan = tracked
    path = tmp_path / "plan.csv"
    path.write_text(plan_to_csv(plan))
    back = read_plan(path, kr270n)
    assert back.stations == plan.stations and np.array_equal(back.points, plan.points)
    assert all(np.allclose(back.trackers[s], plan.trackers[s]) for s in plan.trackers)
    meas, truth = simulate(kr270n, back, rng=np.random.default_rng(1))
    from doe.simulate import execution_order
    order = execution_order(back)
    seen = np.zeros((order.size, kr270n.n_points), dtype=bool)
    seen[meas.config, meas.point - 1] = True
    assert np.array_equal(seen, back.points[order])
    # Each measurement from its station, the tracker where the plan puts it: y = R (p - c).
    for sid, (R, t) in truth.station_poses.items():
        assert np.allclose(-R.T @ t, back.trackers[sid], atol=1e-9)
    assert [meas.station_ids[s] for s in meas.station[meas.config == 0][:1]] == [back.stations[order[0]]]


def test_refinement_keeps_the_visible_points(kr270n, tracked):
    f, space, plan = tracked
    ex = space.exact("test-pose", 12)
    st, vis = space.station[ex.indices], space.visible[ex.indices]
    rp = refine_poses(kr270n, space.unknowns, space.q[ex.indices], ex.repeats, space.criterion("test-pose"),
                      space.scale, feasibility=f, station=st, visible=vis, max_iterations=8)
    assert rp.accepted and rp.value < rp.start_value
    for s in range(2):
        mine = st == s
        if np.any(mine):
            here = _visible_here(kr270n, rp.q[mine], f.trackers[s], 50.0, 30.0)
            assert np.array_equal(here, vis[mine])


def test_simulate_refuses_stations_for_a_plan_with_stations(kr270n, tracked, tmp_path, capsys):
    _, _, plan = tracked
    path = tmp_path / "plan.csv"
    path.write_text(plan_to_csv(plan))
    robot_file = tmp_path / "kr270n.toml"
    from model.robot_file import dump_robot_toml
    robot_file.write_text(dump_robot_toml(kr270n))
    out = tmp_path / "meas.csv"
    status = main(["simulate", str(path), "--robot", str(robot_file), "-o", str(out), "--stations", "2"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "--stations" in err
    assert not out.exists()


def test_evaluate_uses_the_plans_stations_and_points(kr270n, tracked):
    # rho0 from the rows of the visible points only, each pose's station its own unknowns,
    # assembled here from model.unknowns.measurement_jacobian (not doe.information).
    from doe.evaluate import evaluate
    from model.unknowns import Unknowns, measurement_jacobian

    _, _, plan = tracked
    ids = plan.station_ids
    assert len(ids) == 2                       # both placements used
    unknowns = Unknowns.build(kr270n, station_ids=ids)
    st = np.array([ids.index(s) for s in plan.stations])
    H = measurement_jacobian(kr270n, plan.q, unknowns, station_of_config=st,
                             station_poses=[(np.eye(3), np.zeros(3))] * 2)       # (m, n_pts, 3, n_x)
    M = sum(r * H[i, j].T @ H[i, j] for i, r in enumerate(plan.repeats) for j in np.flatnonzero(plan.points[i]))
    J0 = np.zeros((3, unknowns.size))
    J0[:, :18] = kr270n.parameter_jacobian(kr270n.test_pose[None], points=kr270n.tcp[None])[0, 0]
    from model.tool import tcp_sensitivity
    R0, _ = kr270n.flange_pose(kr270n.test_pose[None])
    S = tcp_sensitivity(kr270n.tool_points, kr270n.tcp)
    for j in range(3):
        J0[:, unknowns.point_slice(j + 1)] = R0[0] @ S[:, j, :]
    expected = 0.01 * np.sqrt(np.trace(J0 @ np.linalg.solve(M, J0.T)))
    result = evaluate(kr270n, plan, trials=2, seed=0)
    assert result.rho0 == pytest.approx(expected, rel=1e-6)
    assert result.failures == 0 and np.all(np.isfinite(result.errors))
    # Every point seen from one station would claim better accuracy: the columns matter.
    from doe.plan import Plan
    assert evaluate(kr270n, Plan(plan.q, plan.repeats)).rho0 < 0.99 * result.rho0


@pytest.mark.parametrize("argv, match", [
    (["--tracker", "3000,0"], "--tracker"),
    (["--tracker", "3000,0,1000"], "normals"),                 # planar2r has no normals
    (["--joint-margin", "200"], "joint 1"),
    (["--joint-margin", "-1"], "--joint-margin"),
])
def test_design_feasibility_mistakes_are_one_line(argv, match, tmp_path, capsys):
    plan, report = tmp_path / "plan.csv", tmp_path / "design.json"
    status = main(["design", "--robot", "planar2r", "--test-pose=-45,20", "--measurements", "4",
                   "--candidates", "50", "-o", str(plan), "--report", str(report)] + argv)
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and match in err
    assert not plan.exists() and not report.exists()


def test_placements_that_do_not_pay_are_left_out(kr270n, tracked):
    # With 6 poses, a second placement's six station unknowns cost more than its view brings:
    # the set chosen is at least as good as every placement together (same candidates), has
    # station unknowns for its own placements only, and its plan uses them from their positions.
    from doe.optimal_design import _choose_placements

    f, space, _ = tracked
    chosen, (plan, _, _) = _choose_placements(space, "test-pose", 12, 6, refine=False)
    full, _, _ = space.plan("test-pose", 12, 6, refine=False)
    assert chosen.rho0(plan) <= space.rho0(full)
    assert chosen.unknowns.station_ids == chosen.station_labels
    assert set(plan.stations) <= set(chosen.station_labels) and set(plan.trackers) == set(chosen.station_labels)
    for sid in plan.stations:
        assert np.allclose(plan.trackers[sid], f.trackers[int(sid[1:]) - 1])
    # The points marked are those seen from the station's own tracker.
    for sid in set(plan.stations):
        mine = np.array([s == sid for s in plan.stations])
        here = _visible_here(kr270n, plan.q[mine], f.trackers[int(sid[1:]) - 1], 50.0, 30.0)
        assert np.array_equal(here, plan.points[mine])
