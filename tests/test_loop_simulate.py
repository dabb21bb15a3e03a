"""``doe simulate``: synthetic data consistent with its truth, noise with the stated covariance."""

import csv
import json

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from doe.plan import Plan, plan_to_csv
from doe.simulate import execution_order, simulate, station_rotation, truth_document

KR_PLAN = Plan(np.array([[0, -90, 90, 0, 45, 0], [30, -60, 60, 20, -45, 10],
                         [-30, -100, 100, -20, 60, -30], [60, -40, 20, 40, 30, 50],
                         [-60, -120, 130, 90, -60, -50], [90, -80, 40, -90, 80, 90]], float),
               np.array([3, 3, 3, 3, 3, 3]))


@pytest.fixture
def kr270():
    return model.load_robot("kr270")


def _read_csv(path):
    rows = [r for r in csv.reader(open(path)) if r and not r[0].startswith("#")]
    return rows[0], rows[1:]


def _positions_from_truth_document(doc, q, point, station):
    """Tracker-frame positions recomputed from truth.json alone."""
    robot = model.robot_from_dict(doc["robot"])
    dev = {p["name"]: p["deviation"] for p in doc["parameters"]}
    u = np.array([t["estimate"] for t in doc["tool_points"]])
    stations = {s["id"]: (station_rotation(s["rotation"]), np.array(s["translation"])) for s in doc["stations"]}
    p = robot.positions(q, dev, points=u)                       # (rows, n_pts, 3)
    p = p[np.arange(len(point)), point - 1]
    out = np.empty_like(p)
    for k, sid in enumerate(station):
        R, t = stations[sid]
        out[k] = t + R @ p[k]
    return out


def test_cli_round_trip_positions_recomputed_from_truth_match_to_noise_level(tmp_path, kr270):
    plan_path = tmp_path / "plan.csv"
    plan_path.write_text(plan_to_csv(KR_PLAN))
    meas, truth = tmp_path / "meas.csv", tmp_path / "truth.json"
    status = doe_main(["simulate", str(plan_path), "-o", str(meas), "--truth", str(truth),
                       "--stations", "2", "--seed", "3", "--sigma", "0.01"])
    assert status == 0
    header, rows = _read_csv(meas)
    assert header == ["config", "q1", "q2", "q3", "q4", "q5", "q6", "point", "x", "y", "z", "station"]
    assert len(rows) == 18 * 3
    q = np.array([[float(v) for v in r[1:7]] for r in rows])
    point = np.array([int(r[7]) for r in rows])
    xyz = np.array([[float(v) for v in r[8:11]] for r in rows])
    station = [r[11] for r in rows]
    doc = json.loads(truth.read_text())
    assert doc["schema_version"] == 1 and doc["sigma"] == 0.01
    assert [p["name"] for p in doc["parameters"]] == list(kr270.parameter_names)
    for p in doc["parameters"]:
        assert p["estimate"] == pytest.approx(p["nominal"] + p["deviation"])
    e = xyz - _positions_from_truth_document(doc, q, point, station)
    # e is the noise (plus 1e-6 mm of CSV rounding): sum(e^2) / sigma^2 ~ chi2(162), two-sided at
    # 9e-4; and max |e| of 162 normals exceeds 5 sigma with probability 162 * 5.7e-7 < 1e-4.
    # Catches a noise std off by 20 % (e.g. sigma applied to the distance, not per coordinate).
    from scipy.stats import chi2
    assert np.max(np.abs(e)) < 5.0 * 0.01
    lo, hi = chi2.ppf([4.5e-4, 1 - 4.5e-4], e.size)
    assert lo < np.sum(e * e) / 0.01 ** 2 < hi
    # Two stations, each seeing every pose (execution in passes, cut in two blocks).
    for sid in ("S1", "S2"):
        poses = {tuple(qk) for qk, s in zip(q, station) if s == sid}
        assert len(poses) == 6
    # Deviations are real: the nominal robot does not explain the data.
    doc_nominal = dict(doc, parameters=[dict(p, deviation=0.0) for p in doc["parameters"]])
    e_nom = xyz - _positions_from_truth_document(doc_nominal, q, point, station)
    assert np.sqrt(np.mean(e_nom ** 2)) > 0.05


def test_library_noise_is_exactly_what_was_added(kr270):
    m, truth = simulate(kr270, KR_PLAN, rng=np.random.default_rng(1), sigma=0.02)
    true_robot_points = truth.robot.positions(m.q, truth.deviations, points=truth.tool_points)
    R, t = truth.station_poses["S1"]
    y = t + true_robot_points[m.config, m.point - 1] @ R.T
    np.testing.assert_allclose(m.xyz - y, truth.noise, atol=1e-9)
    # The station is metres away from the robot and arbitrarily rotated.
    c = -R.T @ t
    assert 2500 <= np.hypot(c[0], c[1]) <= 5000
    # Execution in passes: pose order 1..6 three times.
    np.testing.assert_array_equal(execution_order(KR_PLAN), np.tile(np.arange(6), 3))


def test_tracker_noise_has_the_stated_covariance(kr270):
    A, B, C = 0.05, 0.002, 5.0      # mm, mm, um per m
    one_pose = Plan(KR_PLAN.q[:1], np.array([3000]))
    m, truth = simulate(kr270, one_pose, rng=np.random.default_rng(7), tracker_noise=(A, B, C))
    R, t = truth.station_poses["S1"]
    p = truth.robot.positions(m.q, truth.deviations, points=truth.tool_points)[m.config, m.point - 1]
    y = t + p @ R.T
    e = m.xyz - y
    for j in (1, 2, 3):
        rows = m.point == j
        d = np.linalg.norm(y[rows][0])
        ell = y[rows][0] / d
        s = B + 1e-6 * C * d
        Sigma = A * A * np.outer(ell, ell) + s * s * (np.eye(3) - np.outer(ell, ell))
        # Whitened noise must have identity covariance.
        w, V = np.linalg.eigh(Sigma)
        z = e[rows] @ (V / np.sqrt(w))
        # 3,000 whitened samples: diagonal of S has std sqrt(2 / T) = 0.026, off-diagonal
        # 1 / sqrt(T) = 0.018.  3 points x (6 entries + 2 stds) = 24 checks, Bonferroni at 1e-3
        # family-wise: 4.06 standard errors each.  Catches radial and transverse stds swapped, or
        # the C term in um per mm instead of per m.
        T = z.shape[0]
        S = z.T @ z / T
        zc = 4.06
        assert np.all(np.abs(np.diag(S) - 1) < zc * np.sqrt(2 / T)), S
        assert np.all(np.abs(S[np.triu_indices(3, 1)]) < zc / np.sqrt(T)), S
        radial = e[rows] @ ell
        assert np.std(radial) == pytest.approx(A, rel=zc / np.sqrt(2 * T))
        transverse = e[rows] - np.outer(radial, ell)
        assert np.sqrt(np.mean(np.sum(transverse ** 2, axis=1)) / 2) == pytest.approx(s, rel=zc / np.sqrt(4 * T))
        assert s < 0.5 * A      # the two stds are told apart


def test_missing_points_keep_every_measurement(kr270):
    m, truth = simulate(kr270, KR_PLAN, rng=np.random.default_rng(2), missing=0.5)
    assert m.n_rows == 54 - 27
    assert truth.info["rows_dropped"] == 27
    assert set(m.config) == set(range(18))


def test_known_base_and_tool_are_exact_and_deviations_respect_fix_and_bounds():
    planar = model.load_robot("planar2r")
    m, truth = simulate(planar, np.array([[0.0, -46.0], [0.0, 46.0]]), rng=np.random.default_rng(0),
                        sigma=0.0, fix=("px2",))
    R, t = truth.station_poses["S1"]
    np.testing.assert_array_equal(R, np.eye(3))
    np.testing.assert_array_equal(t, np.zeros(3))
    np.testing.assert_array_equal(truth.tool_points, planar.tool_points)
    assert truth.deviations[planar.parameter_index("px2")] == 0.0
    assert truth.deviations[planar.parameter_index("px1")] != 0.0
    assert not m.has_station_column

    doc = model.robot_to_dict(model.load_robot("kr270"))
    for item in doc["chain"]:
        if item.get("param") == "px1":
            item["bounds"] = [0.0, 0.1]
    bounded = model.robot_from_dict(doc)
    for seed in range(20):
        _, truth = simulate(bounded, KR_PLAN, rng=np.random.default_rng(seed))
        assert 0.0 <= truth.deviations[bounded.parameter_index("px1")] <= 0.1


def test_deviation_std_is_the_stated_one(kr270):
    rng = np.random.default_rng(5)
    devs = np.array([simulate(kr270, KR_PLAN.q[:1], rng=rng, deviation_std=(0.3, 0.02))[1].deviations
                     for _ in range(300)])
    mm = np.array([u == "mm" for u in kr270.parameter_units])
    assert np.sqrt(np.mean(devs[:, mm] ** 2)) == pytest.approx(0.3, rel=0.05)
    assert np.sqrt(np.mean(devs[:, ~mm] ** 2)) == pytest.approx(0.02, rel=0.05)


def test_truth_document_layout(kr270):
    _, truth = simulate(kr270, KR_PLAN, rng=np.random.default_rng(0), stations=2)
    doc = truth_document(truth)
    assert set(doc) >= {"schema_version", "robot", "parameters", "stations", "tool_points", "sigma", "covariance"}
    assert [s["id"] for s in doc["stations"]] == ["S1", "S2"]
    R = station_rotation(doc["stations"][1]["rotation"])
    np.testing.assert_allclose(R, truth.station_poses["S2"][0], atol=1e-12)
    assert len(doc["covariance"]["names"]) == 18 + 12 + 9


@pytest.mark.parametrize("flags, message", [
    (["--missing", "1.5"], "--missing"),
    (["--stations", "0"], "--stations"),
    (["--stations", "40"], "--stations"),
    (["--tracker-noise", "0.01,0.005"], "--tracker-noise"),
    (["--deviation-std", "a,b"], "--deviation-std"),
])
def test_cli_errors_exit_2_with_one_line_and_no_file(tmp_path, capsys, flags, message):
    plan_path = tmp_path / "plan.csv"
    plan_path.write_text(plan_to_csv(KR_PLAN))
    out = tmp_path / "meas.csv"
    status = doe_main(["simulate", str(plan_path), "-o", str(out), "--truth", str(tmp_path / "t.json")] + flags)
    err = capsys.readouterr().err
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not out.exists() and not (tmp_path / "t.json").exists()


def test_cli_plan_out_of_limits_names_the_pose(tmp_path, capsys):
    plan_path = tmp_path / "plan.csv"
    plan_path.write_text("pose,q1,q2,q3,q4,q5,q6,repeats\nA,0,10,90,0,45,0,1\n")
    out = tmp_path / "meas.csv"
    assert doe_main(["simulate", str(plan_path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pose A" in err and "limits" in err and not out.exists()


@pytest.mark.parametrize("outputs, message", [
    (("m.csv", "m.csv"), "-o {d}/m.csv and --truth {d}/m.csv name the same file"),
    (("m.csv", "./sub/../m.csv"), "name the same file"),
    (("m.csv", "adir"), "--truth {d}/adir: is a directory"),
    (("adir", "t.json"), "-o {d}/adir: is a directory"),
    (("plan.csv", "t.json"), "-o {d}/plan.csv: is the plan being read"),
])
def test_cli_output_paths_are_checked_before_anything_is_written(tmp_path, capsys, outputs, message):
    plan_path = tmp_path / "plan.csv"
    plan_path.write_text(plan_to_csv(KR_PLAN))
    (tmp_path / "adir").mkdir()
    (tmp_path / "sub").mkdir()
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    out, truth = (f"{tmp_path}/{name}" for name in outputs)
    status = doe_main(["simulate", str(plan_path), "-o", out, "--truth", truth])
    err = capsys.readouterr().err
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and message.format(d=tmp_path) in err, err
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == before
    assert plan_path.read_text() == plan_to_csv(KR_PLAN)
    assert list((tmp_path / "adir").iterdir()) == []


def test_cli_a_failing_truth_write_removes_the_measurement_file_it_created(tmp_path, capsys, monkeypatch):
    import model.cli_support as command   # write_files_atomic writes through it
    from model.errors import UserError

    plan_path = tmp_path / "plan.csv"
    plan_path.write_text(plan_to_csv(KR_PLAN))
    out, truth = tmp_path / "meas.csv", tmp_path / "t.json"
    real = command.write_text_atomic

    def failing(path, text):
        if str(path) == str(truth):
            raise UserError(f"{path}: cannot write (disk full)")
        real(path, text)

    monkeypatch.setattr(command, "write_text_atomic", failing)
    status = doe_main(["simulate", str(plan_path), "-o", str(out), "--truth", str(truth)])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and "disk full" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv"]
    # Both written when nothing fails.
    monkeypatch.setattr(command, "write_text_atomic", real)
    assert doe_main(["simulate", str(plan_path), "-o", str(out), "--truth", str(truth)]) == 0
    assert out.exists() and json.loads(truth.read_text())["schema_version"] == 1
    # A failing rerun with another seed leaves the previous pair as it was (not a new CSV beside
    # the old truth).
    pair = (out.read_text(), truth.read_text())
    monkeypatch.setattr(command, "write_text_atomic", failing)
    assert doe_main(["simulate", str(plan_path), "-o", str(out), "--truth", str(truth), "--seed", "5"]) == 2
    assert (out.read_text(), truth.read_text()) == pair
    assert sorted(p.name for p in tmp_path.iterdir()) == ["meas.csv", "plan.csv", "t.json"]


def test_cli_plan_in_radians_is_an_error_and_converted_with_angle_unit_rad(tmp_path, capsys):
    plan_path = tmp_path / "plan.csv"
    plan_path.write_text(plan_to_csv(Plan(np.radians(KR_PLAN.q), KR_PLAN.repeats)))
    out = tmp_path / "meas.csv"
    assert doe_main(["simulate", str(plan_path), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and str(plan_path) in err and "--angle-unit rad" in err and not out.exists()
    assert doe_main(["simulate", str(plan_path), "-o", str(out), "--angle-unit", "rad"]) == 0
    capsys.readouterr()
    converted = tmp_path / "deg.csv"
    plan_path.write_text(plan_to_csv(KR_PLAN))
    assert doe_main(["simulate", str(plan_path), "-o", str(converted)]) == 0
    joints = lambda p: np.array([[float(v) for v in ln.split(",")[1:7]] for ln in p.read_text().splitlines()
                                 if not ln.startswith(("#", "config"))])  # noqa: E731
    # The same poses, to the plan file's 6 decimals of a radian (6e-5 deg).
    np.testing.assert_allclose(joints(out), joints(converted), atol=6e-5)
    # Degrees (the same plan): no warning.
    plan_path.write_text(plan_to_csv(KR_PLAN))
    assert doe_main(["simulate", str(plan_path), "-o", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err


def test_truth_document_has_result_json_fields():
    # SPEC: truth.json has result.json's layout; the truth's residual is the noise itself.
    robot = model.load_robot("kr270")
    m, truth = simulate(robot, KR_PLAN, rng=np.random.default_rng(8), sigma=0.02)
    doc = truth_document(truth)
    for key in ("robot", "parameters", "stations", "tool_points", "sigma", "chi2_dof", "residuals",
                "iterations", "converged"):
        assert key in doc, key
    assert doc["iterations"] == 0 and doc["converged"] is True
    assert doc["chi2_dof"] == pytest.approx(doc["sigma"] ** 2)
    e = truth.noise.reshape(-1, 3)
    assert doc["residuals"]["after"]["coordinate"]["rms"] == pytest.approx(np.sqrt(np.mean(e ** 2)))


def test_plan_file_has_no_negative_zero():
    text = plan_to_csv(Plan(np.array([[-1e-9, 45.0]]), np.array([2])))
    assert text.splitlines()[1] == "1,0.000000,45.000000,2"
