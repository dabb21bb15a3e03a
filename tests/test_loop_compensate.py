"""``identify compensate``: the corrected joints put the tool where the nominal robot would."""

import json

import numpy as np
import pytest

import model
from doe.plan import Plan
from doe.simulate import simulate, truth_document
from identify.__main__ import main as identify_main
from identify.compensate import CalibratedModel, TargetError, compensate, model_from_result, \
    predicted_tcp_error
from model.errors import DataFileError
from model.unknowns import Unknowns

TARGETS = np.array([[76.7, -56.9, 89.3, 45.1, 76.0, 57.2],
                    [0.0, -90.0, 90.0, 0.0, 45.0, 0.0],
                    [-120.0, -30.0, 20.0, 150.0, -80.0, 170.0]])
PLAN = Plan(TARGETS, np.array([1, 1, 1]))


@pytest.fixture
def kr270():
    return model.load_robot("kr270")


def _tcp(robot, q):
    return robot.positions(q, points=robot.tcp[None, :])[:, 0]


def _true_model(robot, seed, **kwargs):
    _, truth = simulate(robot, PLAN, rng=np.random.default_rng(seed), **kwargs)
    return truth, model_from_result(json.loads(json.dumps(truth_document(truth))))


def test_zero_deviations_and_nominal_tool_leave_targets_unchanged(kr270):
    unknowns = Unknowns.build(kr270)
    m = CalibratedModel(kr270, np.zeros(18), kr270.tool_points.copy(), unknowns,
                        np.zeros((unknowns.size, unknowns.size)))
    for position_only in (False, True):
        r = compensate(m, TARGETS, position_only=position_only)
        np.testing.assert_allclose(r.q, TARGETS, atol=1e-12)
        assert np.all(r.iterations == 0)
    np.testing.assert_array_equal(predicted_tcp_error(m, TARGETS), 0.0)


def test_compensation_with_the_true_model_puts_the_true_tool_on_target(kr270):
    truth, m = _true_model(kr270, seed=4)
    true_robot = truth.true_robot()
    r = compensate(m, TARGETS)
    assert np.max(np.abs(r.q - TARGETS)) > 0.01          # a real correction
    np.testing.assert_allclose(_tcp(true_robot, r.q), _tcp(kr270, TARGETS), atol=1e-6)
    # Orientation: the true tool (its least-squares rigid frame) has the nominal orientation.
    R_u, _ = model.tool.rigid_fit(kr270.tool_points, truth.tool_points)
    R_true, _ = true_robot.flange_pose(r.q)
    R_nom, _ = kr270.flange_pose(TARGETS)
    np.testing.assert_allclose(R_true @ R_u, R_nom, atol=1e-12)
    # Uncompensated, the true TCP is far from the target.
    assert np.min(np.linalg.norm(_tcp(true_robot, TARGETS) - _tcp(kr270, TARGETS), axis=1)) > 0.1


def test_position_only_matches_the_tcp_with_the_smallest_joint_change(kr270):
    truth, m = _true_model(kr270, seed=5)
    true_robot = truth.true_robot()
    r = compensate(m, TARGETS, position_only=True)
    goal = _tcp(kr270, TARGETS)
    np.testing.assert_allclose(_tcp(true_robot, r.q), goal, atol=1e-6)
    full = compensate(m, TARGETS)
    rng = np.random.default_rng(0)
    for k in range(len(TARGETS)):
        change = np.linalg.norm(r.q[k] - TARGETS[k])
        assert change < np.linalg.norm(full.q[k] - TARGETS[k])
        # Alternatives that reach the same TCP: move along the null space of the TCP Jacobian
        # at the solution and project back onto the constraint from there.
        J = true_robot.joint_jacobian(r.q[k:k + 1], points=true_robot.tcp[None])[0, 0]
        null = np.linalg.svd(J)[2][3:]
        for _ in range(5):
            alt = r.q[k] + 0.05 * rng.normal(size=3) @ null
            for _ in range(20):
                e = goal[k] - _tcp(true_robot, alt[None])[0]
                Jk = true_robot.joint_jacobian(alt[None], points=true_robot.tcp[None])[0, 0]
                alt = alt + np.linalg.lstsq(Jk, e, rcond=None)[0]
            assert np.linalg.norm(goal[k] - _tcp(true_robot, alt[None])[0]) < 1e-8
            assert np.linalg.norm(alt - TARGETS[k]) > change


def test_predicted_error_is_the_propagated_covariance(kr270):
    # px1 is a pure translation: dTCP/dpx1 is a unit vector, so the error is its std.
    unknowns = Unknowns.build(kr270)
    C = np.zeros((unknowns.size, unknowns.size))
    C[unknowns.index("px1"), unknowns.index("px1")] = 0.03 ** 2
    m = CalibratedModel(kr270, np.zeros(18), kr270.tool_points.copy(), unknowns, C)
    np.testing.assert_allclose(predicted_tcp_error(m, TARGETS), 0.03, rtol=1e-12)
    # A tool point's std moves the centroid TCP by 1/3 of it along each axis.
    C = np.zeros((unknowns.size, unknowns.size))
    C[unknowns.point_slice(2), unknowns.point_slice(2)] = np.eye(3) * 0.06 ** 2
    m = CalibratedModel(kr270, np.zeros(18), kr270.tool_points.copy(), unknowns, C)
    np.testing.assert_allclose(predicted_tcp_error(m, TARGETS[:1]), np.sqrt(3) * 0.02, rtol=1e-6)


def test_targets_out_of_limits_singular_or_unreachable_raise(kr270):
    m = CalibratedModel(kr270, kr270.deviation_vector({"dq2": 0.05}), kr270.tool_points.copy())
    with pytest.raises(TargetError, match="target 2: target q2 = 10.* outside the joint limits"):
        compensate(m, np.array([TARGETS[0], [0, 10, 90, 0, 45, 0]]))
    # q2 at its lower limit: the dq2 correction pushes it out.
    with pytest.raises(TargetError, match="target 1: corrected joints q2 = -145.05.* outside"):
        compensate(m, np.array([[0, -145, 90, 0, 45, 0]]))
    with pytest.raises(TargetError, match="near a singularity"):
        compensate(m, np.array([[0, -90, 90, 0, 0.0, 0]]))
    # The wrist singularity does not matter for the TCP position alone.
    compensate(m, np.array([[0, -90, 90, 0, 0.0, 0]]), position_only=True)
    planar = model.load_robot("planar2r")
    m2 = CalibratedModel(planar, np.array([0.5, -0.3]), planar.tool_points.copy())
    with pytest.raises(TargetError, match="use --position-only"):
        compensate(m2, np.array([[-45.0, 20.0]]))
    r = compensate(m2, np.array([[-45.0, 20.0]]), position_only=True)
    true_planar = planar.with_deviations(np.array([0.5, -0.3]))
    np.testing.assert_allclose(_tcp(true_planar, r.q), _tcp(planar, np.array([[-45.0, 20.0]])), atol=1e-9)


def _write_result(tmp_path, kr270, seed=4):
    truth, _ = _true_model(kr270, seed)
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(truth_document(truth)))
    return truth, path


def test_cli_writes_corrected_columns_and_error(tmp_path, kr270, capsys):
    truth, result = _write_result(tmp_path, kr270)
    targets = tmp_path / "targets.csv"
    targets.write_text("# program\nid,q1,q2,q3,q4,q5,q6\n" +
                       "".join(f"p{k},{','.join(str(v) for v in q)}\n" for k, q in enumerate(TARGETS)))
    out = tmp_path / "out.csv"
    assert identify_main(["compensate", str(targets), "--result", str(result), "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    # Issue 10 on purpose: the header gains dq_max (deg, against the nominal joints) and status.
    assert lines[0] == "id,q1,q2,q3,q4,q5,q6,error,dq_max,status"
    q = np.array([[float(v) for v in line.split(",")[1:7]] for line in lines[1:]])
    assert [line.split(",")[0] for line in lines[1:]] == ["p0", "p1", "p2"]
    assert all(float(line.split(",")[-3]) == 0.0 for line in lines[1:])   # truth: zero covariance
    assert all(line.split(",")[-1] == "ok" for line in lines[1:])
    np.testing.assert_allclose(_tcp(truth.true_robot(), q), _tcp(kr270, TARGETS), atol=1e-5)
    dq_max = np.array([float(line.split(",")[-2]) for line in lines[1:]])
    np.testing.assert_allclose(dq_max, np.max(np.abs(q - TARGETS), axis=1), atol=2e-6)


@pytest.mark.parametrize("row, message", [
    ("0,10,90,0,45,0", "targets.csv:3: target q2 = 10"),
    ("0,-90,90,0,0,0", "targets.csv:3: target near a singularity"),
    ("0,-90,90,0,nan,0", "targets.csv:3: joint values must be finite"),
    ("0,-90,90,0,45", "targets.csv:3: expected 6 cells"),
])
def test_cli_errors_name_the_row_exit_2_no_file(tmp_path, kr270, capsys, row, message):
    _, result = _write_result(tmp_path, kr270)
    targets = tmp_path / "targets.csv"
    targets.write_text(f"q1,q2,q3,q4,q5,q6\n76.7,-56.9,89.3,45.1,76.0,57.2\n{row}\n")
    out = tmp_path / "out.csv"
    assert identify_main(["compensate", str(targets), "--result", str(result), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_cli_result_without_covariance_or_bad_header(tmp_path, kr270, capsys):
    _, result = _write_result(tmp_path, kr270)
    doc = json.loads(result.read_text())
    del doc["covariance"]
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(doc))
    targets = tmp_path / "targets.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n76.7,-56.9,89.3,45.1,76.0,57.2\n")
    assert identify_main(["compensate", str(targets), "--result", str(bare)]) == 2
    assert "covariance" in capsys.readouterr().err
    targets.write_text("q1,q2,q3,q4,q5\n76.7,-56.9,89.3,45.1,76.0\n")
    assert identify_main(["compensate", str(targets), "--result", str(result)]) == 2
    assert "q6" in capsys.readouterr().err


def test_cli_with_an_identification_result(tmp_path, kr270, capsys):
    import identify

    plan = Plan(np.array([[38, -144, 110, 79, -35, -9], [-70, -3, 4, -160, 64, -69],
                          [-36, -11, -95, -8, 95, 16], [-53, -57, 106, -93, 123, 110],
                          [-167, -81, 19, -66, 122, 58], [137, -127, 33, -8, 57, -37]], float),
                np.array([3, 3, 3, 3, 3, 3]))
    measurements, truth = simulate(kr270, plan, rng=np.random.default_rng(8), sigma=0.01)
    result = identify.identify(kr270, measurements)
    path = tmp_path / "result.json"
    path.write_text(json.dumps(identify.result_document(result, kr270)))
    targets = tmp_path / "targets.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n" + "".join(",".join(str(v) for v in q) + "\n" for q in TARGETS))
    assert identify_main(["compensate", str(targets), "--result", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    q = np.array([[float(v) for v in line.split(",")[:6]] for line in lines[1:]])
    error = np.array([float(line.split(",")[6]) for line in lines[1:]])
    # The predicted error is the a-posteriori one: sqrt(trace(J0 C J0^T)) with the result's covariance.
    m = model_from_result(json.loads(path.read_text()))
    np.testing.assert_allclose(error, predicted_tcp_error(m, q), atol=1e-6)
    # The true robot lands near the target, within a few predicted errors; without compensation, mm away.
    # The miss is (to first order) a zero-mean Gaussian 3-vector with E|e|^2 = error^2, so
    # P(|e| > 4 error) <= P(|N(0,1)| > 4) = 6.3e-5 per target (the worst case, all variance on one
    # axis): below 1e-3 for the targets here together.  Catches an error column that is the std
    # of one coordinate, or compensation toward the nominal instead of the identified robot.
    miss = np.linalg.norm(_tcp(truth.true_robot(), q) - _tcp(kr270, TARGETS), axis=1)
    assert len(TARGETS) * 6.3e-5 < 1e-3
    assert np.all(miss < 4 * error)
    assert np.all(np.linalg.norm(_tcp(truth.true_robot(), TARGETS) - _tcp(kr270, TARGETS), axis=1) > 0.5)


def _parameter(doc, name):
    return next(p for p in doc["parameters"] if p["name"] == name)


def _edit(doc, how):
    doc = json.loads(json.dumps(doc))
    how(doc)
    return doc


def _set(doc, name, **fields):
    _parameter(doc, name).update(fields)


STRICT_CASES = [
    ("schema 2", lambda d: d.update(schema_version=2), "schema_version: expected 1, got 2"),
    ("schema missing", lambda d: d.pop("schema_version"), "'schema_version'"),
    ("parameter missing", lambda d: d["parameters"].remove(_parameter(d, "px2")), "parameters: missing px2"),
    ("parameter twice", lambda d: d["parameters"].append(dict(_parameter(d, "dq3"))), "dq3 is listed twice"),
    ("unknown parameter", lambda d: _parameter(d, "px1").update(name="px9"), "'px9' is not a parameter"),
    ("estimate text", lambda d: _set(d, "px3", estimate="x"), "px3: estimate: expected a finite number"),
    ("estimate NaN", lambda d: _set(d, "pz3", estimate=float("nan")), "pz3: estimate: expected a finite number"),
    ("deviation missing", lambda d: _parameter(d, "dq4").pop("deviation"), "dq4: missing key 'deviation'"),
    ("deviation inconsistent", lambda d: _set(d, "px2", deviation=_parameter(d, "px2")["deviation"] + 1e-3),
     "px2: deviation"),
    ("estimate inconsistent", lambda d: _set(d, "phiz5", estimate=_parameter(d, "phiz5")["estimate"] + 1e-6),
     "phiz5: deviation"),
    ("nominal not the robot's", lambda d: _set(d, "px1", nominal=351.0, estimate=351.0 + _parameter(d, "px1")[
        "deviation"]), "px1: nominal 351.0 differs"),
    ("tool points empty", lambda d: d.update(tool_points=[]), "tool_points: missing point(s) 1, 2, 3"),
    ("tool point missing", lambda d: d["tool_points"].pop(1), "tool_points: missing point(s) 2"),
    ("tool point twice", lambda d: d["tool_points"].append(dict(d["tool_points"][0])), "point 1 is listed twice"),
    ("tool point short", lambda d: d["tool_points"][2].update(estimate=[1.0, 2.0]), "point 3: estimate"),
    ("tool point bool", lambda d: d["tool_points"][0].update(point=True), "tool_points[0].point"),
    ("covariance name dropped", lambda d: d["covariance"]["names"].pop(), "covariance: names"),
    ("covariance name unknown", lambda d: d["covariance"]["names"].__setitem__(0, "S1.q"), "covariance: names"),
    ("covariance fixed listed", lambda d: _set(d, "px1", fixed=True), "covariance: names: px1 is fixed"),
    ("covariance station unknown", lambda d: d["stations"][0].update(id="S7"), "station S1 is not in stations"),
    ("covariance NaN", lambda d: d["covariance"]["matrix"][0].__setitem__(0, float("nan")), "covariance: matrix"),
    ("covariance asymmetric", lambda d: d["covariance"]["matrix"][0].__setitem__(1, 1.0), "not symmetric"),
    ("covariance ragged", lambda d: d["covariance"]["matrix"][3].pop(), "covariance: matrix"),
]


@pytest.mark.parametrize("how, message", [c[1:] for c in STRICT_CASES], ids=[c[0] for c in STRICT_CASES])
def test_a_result_that_is_not_exactly_an_identification_is_a_one_line_error(tmp_path, kr270, capsys, how,
                                                                            message):
    truth, good = _write_result(tmp_path, kr270)
    doc = _edit(json.loads(good.read_text()), how)
    bad = tmp_path / "result.json"
    bad.write_text(json.dumps(doc))
    targets = tmp_path / "targets.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n76.7,-56.9,89.3,45.1,76.0,57.2\n")
    out = tmp_path / "out.csv"
    status = identify_main(["compensate", str(targets), "--result", str(bad), "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"python -m identify compensate: error: {bad}: ") and message in lines[0], lines[0]
    assert not out.exists()
    with pytest.raises(DataFileError, match="result.json"):
        model_from_result(doc)


def test_the_strict_reader_takes_results_and_truths_and_every_parameter_order(tmp_path, kr270):
    truth, path = _write_result(tmp_path, kr270)
    doc = json.loads(path.read_text())
    m = model_from_result(doc)
    np.testing.assert_array_equal(m.deviations, truth.deviations)
    np.testing.assert_array_equal(m.tool_points, truth.tool_points)
    shuffled = _edit(doc, lambda d: (d["parameters"].reverse(), d["tool_points"].reverse()))
    m2 = model_from_result(shuffled)
    np.testing.assert_array_equal(m2.deviations, m.deviations)
    np.testing.assert_array_equal(m2.tool_points, m.tool_points)
    # A deviation that is estimate - nominal up to rounding of the sum (1e-13 mm) is accepted.
    near = _edit(doc, lambda d: _set(d, "px2", deviation=_parameter(d, "px2")["deviation"] + 1e-13))
    assert model_from_result(near).deviations[kr270.parameter_index("px2")] == pytest.approx(
        truth.deviations[kr270.parameter_index("px2")], abs=1e-12)


def test_targets_with_a_bom_are_read_and_radian_targets_are_an_error(tmp_path, kr270, capsys):
    truth, result = _write_result(tmp_path, kr270)
    targets = tmp_path / "targets.csv"
    targets.write_text("q1,q2,q3,q4,q5,q6\n" + "".join(",".join(str(v) for v in q) + "\n" for q in TARGETS),
                       encoding="utf-8-sig")
    assert targets.read_bytes().startswith(b"\xef\xbb\xbf")
    out = tmp_path / "out.csv"
    assert identify_main(["compensate", str(targets), "--result", str(result), "-o", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err
    q = np.array([[float(v) for v in line.split(",")[:6]] for line in out.read_text().splitlines()[1:]])
    np.testing.assert_allclose(_tcp(truth.true_robot(), q), _tcp(kr270, TARGETS), atol=1e-5)
    # The same targets in radians (also a single row): an error naming the flag; with the flag they
    # are converted on reading and the corrected joints are written back in radians.
    for rows in (TARGETS[:2], TARGETS[:1]):
        radians = np.radians(rows)
        targets.write_text("q1,q2,q3,q4,q5,q6\n" + "".join(",".join(str(v) for v in q) + "\n" for q in radians))
        out.unlink(missing_ok=True)
        assert identify_main(["compensate", str(targets), "--result", str(result), "-o", str(out)]) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and str(targets) in err and "--angle-unit rad" in err, err
        assert not out.exists()
        assert identify_main(["compensate", str(targets), "--result", str(result), "-o", str(out),
                              "--angle-unit", "rad"]) == 0
        capsys.readouterr()
        q = np.array([[float(v) for v in line.split(",")[:6]] for line in out.read_text().splitlines()[1:]])
        np.testing.assert_allclose(_tcp(truth.true_robot(), np.degrees(q)), _tcp(kr270, rows), atol=1e-5)


def test_correction_across_plus_minus_180_deg_wraps_instead_of_failing(kr270):
    # q1 or q6 at the +-180 deg limit: a correction past it is the same pose 360 deg away.
    truth, m = _true_model(kr270, seed=4)
    true_robot = truth.true_robot()
    targets = np.array([[s1 * 179.9995, -60.0, 80.0, 20.0, 40.0, s6 * 179.9995]
                        for s1 in (1, -1) for s6 in (1, -1)])
    r = compensate(m, targets)
    assert np.all(kr270.within_limits(r.q))
    assert np.any(np.abs(r.q[:, [0, 5]]) < 179.99)         # at least one joint did wrap
    np.testing.assert_allclose(_tcp(true_robot, r.q), _tcp(kr270, targets), atol=1e-6)
