"""``python -m identify MEAS.csv ...``: result.json as SPEC, tables on stdout, one-line errors."""

import json
import re
import sys

import numpy as np
import pytest

import model
from identify import identify, measurements_to_csv
from identify.__main__ import main
from identify.measurements import read_measurements
from model.rotations import rotation_from_vector
from test_identify_support import simulate_measurements

PARAMETER_KEYS = {"name", "unit", "nominal", "estimate", "deviation", "std", "ci95", "at_bound"}


@pytest.fixture(scope="module")
def kr270():
    return model.load_robot("kr270")


@pytest.fixture(scope="module")
def data(kr270):
    return simulate_measurements(kr270, np.random.default_rng(50), n_configs=18, n_stations=2, missing=0.1)


@pytest.fixture
def meas_csv(tmp_path, data):
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(data[0]))
    return path


def _run(capsys, argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_writes_result_json_as_spec_and_prints_the_tables(tmp_path, capsys, meas_csv, data, kr270):
    out_path = tmp_path / "result.json"
    status, out, err = _run(capsys, [meas_csv, "-o", out_path])
    assert status == 0, err
    assert err == ""
    doc = json.loads(out_path.read_text())
    assert doc["schema_version"] == 1
    assert doc["robot"] == model.robot_to_dict(kr270)
    assert [p["name"] for p in doc["parameters"]] == list(kr270.parameter_names)
    for p in doc["parameters"]:
        assert PARAMETER_KEYS <= set(p)
        assert p["estimate"] == pytest.approx(p["nominal"] + p["deviation"])
        assert p["ci95"][0] < p["estimate"] < p["ci95"][1]
    assert [s["id"] for s in doc["stations"]] == ["S1", "S2"]
    assert all(len(s["translation"]) == 3 and len(s["rotation"]) == 3 and len(s["std"]) == 6
               for s in doc["stations"])
    assert [t["point"] for t in doc["tool_points"]] == [1, 2, 3]
    for key in ("before", "after"):
        r = doc["residuals"][key]
        assert set(r["coordinate"]) == {"max", "rms"} and set(r["distance"]) == {"max", "rms"}
    assert doc["converged"] is True and doc["iterations"] >= 1
    # The document carries exactly what the library computes.
    result = identify(kr270, read_measurements(meas_csv, kr270))
    assert doc["covariance"]["names"] == list(result.names)
    C = np.array(doc["covariance"]["matrix"])
    np.testing.assert_allclose(C, result.covariance, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(C, C.T, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose([p["std"] for p in doc["parameters"]], result.std[:18], rtol=1e-12)
    np.testing.assert_allclose(np.sqrt(np.diag(C)), result.std, rtol=1e-12)
    assert doc["sigma"] == pytest.approx(result.sigma) and doc["chi2_dof"] == pytest.approx(result.chi2_dof)
    # Tables 8 and 9 on stdout.
    assert "Robot parameters" in out and "px1" in out and "phiz5" in out
    assert "coordinate-based  max" in out and "distance-based    max" in out
    assert f"wrote {out_path}" in out


def test_identified_robot_can_be_rebuilt_from_the_document(tmp_path, capsys, meas_csv):
    out_path = tmp_path / "r.json"
    assert _run(capsys, [meas_csv, "-o", out_path])[0] == 0
    doc = json.loads(out_path.read_text())
    robot = model.robot_from_dict(doc["robot"])
    identified = robot.with_deviations({p["name"]: p["deviation"] for p in doc["parameters"]}).replace(
        tool_points=[t["estimate"] for t in doc["tool_points"]])
    m = read_measurements(meas_csv, robot)
    stations = {s["id"]: (rotation_from_vector(np.radians(s["rotation"])), np.array(s["translation"]))
                for s in doc["stations"]}
    p = identified.positions(m.q)[m.config, m.point - 1]
    R = np.stack([stations[s][0] for s in m.station_ids])[m.station]
    t = np.stack([stations[s][1] for s in m.station_ids])[m.station]
    e = m.xyz - t - np.einsum("rab,rb->ra", R, p)
    assert np.sqrt(np.mean(e**2)) == pytest.approx(doc["residuals"]["after"]["coordinate"]["rms"], rel=1e-6)


def test_two_step_sampling_validation_tracker_noise_and_bounds(tmp_path, capsys, meas_csv, kr270):
    rng = np.random.default_rng(51)
    held, _ = simulate_measurements(kr270, rng, n_configs=5, n_stations=2)
    held_path = tmp_path / "held.csv"
    held_path.write_text(measurements_to_csv(held))
    bounds = tmp_path / "bounds.toml"
    bounds.write_text("px1 = [-5.0, 5.0]\ndq2 = [-1.0, 1.0]\n")
    out_path = tmp_path / "res.json"
    status, out, err = _run(capsys, [meas_csv, "-o", out_path, "--method", "two-step", "--sampling", "40",
                                     "--validate", held_path, "--tracker-noise", "0.05,0.02,1",
                                     "--bounds", bounds])
    assert status == 0, err
    doc = json.loads(out_path.read_text())
    assert doc["method"] == "two-step" and doc["step_iterations"]["step1"] > 0
    assert all(len(p["ci95_sampling"]) == 2 for p in doc["parameters"])
    assert doc["sampling"]["samples"] == 40
    assert set(doc["residuals"]["validation"]) >= {"coordinate", "distance"}
    assert doc["weights"]["tracker_noise"]["radial_mm"] == 0.05
    assert "ci95 (sampling)" in out and "validation" in out and "step 1:" in out


def test_plots_are_written_as_png(tmp_path, capsys, meas_csv):
    plots = tmp_path / "plots"
    status, out, err = _run(capsys, [meas_csv, "-o", tmp_path / "r.json", "--plots", plots])
    assert status == 0, err
    for name in ("residual_histograms.png", "residuals_per_configuration.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_without_matplotlib_tell_how_to_install_it(tmp_path, capsys, meas_csv, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    out_path = tmp_path / "r.json"
    status, out, err = _run(capsys, [meas_csv, "-o", out_path, "--plots", tmp_path / "p"])
    assert status == 2
    assert err.strip().splitlines() == [err.strip()]
    assert "pip install robocal[plots]" in err
    assert not out_path.exists()


def _bad_csv(tmp_path, data):
    text = measurements_to_csv(data[0]).splitlines()
    cells = text[3].split(",")
    cells[9] = "nan"
    text[3] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(text) + "\n")
    return path


@pytest.mark.parametrize("case, extra, message", [
    ("missing", [], r"absent.csv: no such measurement file"),
    ("nan", [], r"bad.csv:4: y is 'nan'"),
    ("ok", ["--robot", "no-such-robot"], r"no-such-robot: no such robot"),
    ("ok", ["--fix", "px1,px9"], r"unknown parameter 'px9'"),
    ("ok", ["--known", "stations"], r"--known 'stations'"),
    ("ok", ["--tracker-noise", "0.1,0.2"], r"--tracker-noise '0.1,0.2'"),
    ("ok", ["--qp-solver", "nope"], r"--qp-solver 'nope' is not available.*pip install qpsolvers\[nope\]"),
    ("ok", ["--sampling", "-1"], r"--sampling -1"),
    ("ok", ["--bounds", "absent.toml"], r"absent.toml: no such bounds file"),
    ("ok", ["--validate", "absent.csv"], r"absent.csv: no such measurement file"),
    ("ok", ["-o", "no/such/dir/r.json"], r"directory no/such/dir does not exist"),
    ("few", [], r"cannot identify .*--fix / --known"),
])
def test_user_errors_exit_2_with_one_line_and_no_output(tmp_path, capsys, monkeypatch, data, kr270,
                                                        case, extra, message):
    monkeypatch.chdir(tmp_path)
    if case == "ok":
        path = tmp_path / "meas.csv"
        path.write_text(measurements_to_csv(data[0]))
    elif case == "nan":
        path = _bad_csv(tmp_path, data)
    elif case == "few":
        few, _ = simulate_measurements(kr270, np.random.default_rng(52), n_configs=3)
        path = tmp_path / "few.csv"
        path.write_text(measurements_to_csv(few))
    else:
        path = tmp_path / "absent.csv"
    status, out, err = _run(capsys, [path.name, *extra])
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("python -m identify: error: ")
    assert re.search(message, lines[0]), lines[0]
    assert out == ""                      # in particular no numbers for what cannot be identified
    assert not (tmp_path / "result.json").exists()
    assert list(tmp_path.iterdir()) == [path] if path.exists() else list(tmp_path.iterdir()) == []


def test_bad_bounds_files_name_the_file(tmp_path, capsys, meas_csv):
    for text, message in [("px1 = [1.0]\n", r"px1: expected \[lo, hi\]"),
                          ("px9 = [-1.0, 1.0]\n", r"'px9' is not a parameter of robot kr270"),
                          ("px1 = [1.0, -1.0]\n", r"px1: bounds \[1, -1\] must satisfy lo <= hi"),
                          ("px1 = [1.0, \n", r"not valid TOML")]:
        bounds = tmp_path / "b.toml"
        bounds.write_text(text)
        status, out, err = _run(capsys, [meas_csv, "-o", tmp_path / "r.json", "--bounds", bounds])
        assert status == 2 and f"{bounds}: " in err
        assert re.search(message, err), err
        assert not (tmp_path / "r.json").exists()


def test_suspicious_joints_give_a_warning_line_and_still_identify(tmp_path, capsys, kr270):
    # The robot really was at q2 = -145.5 (just outside q2's limits [-145, 0]) and was measured
    # there: a warning, and a calibration (the data are consistent).
    from test_identify_support import feasible_configurations

    rng = np.random.default_rng(50)
    q = feasible_configurations(kr270, 18, rng)
    q[0, 1] = -145.5
    m, _ = simulate_measurements(kr270, rng, q=q, sigma=0.01, n_stations=2)
    path = tmp_path / "meas.csv"
    path.write_text(measurements_to_csv(m))
    status, out, err = _run(capsys, [path, "-o", tmp_path / "r.json"])
    assert status == 0, err
    warn = [line for line in err.splitlines() if "warning" in line]
    assert len(warn) == 1 and "q2 = -145.5 outside its limits [-145, 0]" in warn[0]
    assert warn[0].startswith("python -m identify: warning: ")


def test_benchmark_scripts_are_named_unlike_any_module_and_run_without_a_path_workaround():
    # A script's own folder comes first on sys.path: benchmarks/identify.py used to shadow the
    # identify package, so it re-ran itself with ``python -P``. Named unlike any importable
    # module, a benchmark imports the installed packages as a plain ``python benchmarks/X.py``.
    import importlib.util
    import subprocess
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    names = sorted(p.stem for p in bench.glob("*.py"))
    assert "identification" in names and "identify" not in names
    for name in names:
        assert importlib.util.find_spec(name) is None, f"benchmarks/{name}.py shadows module {name}"
    for name in ("identification", "montecarlo", "paper"):
        assert "execv" not in (bench / f"{name}.py").read_text(), name
    done = subprocess.run([sys.executable, str(bench / "identification.py"), "--help"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "Timing of identification" in done.stdout


def test_known_base_with_data_far_from_the_base_frame_is_an_error_that_says_why(tmp_path, capsys, meas_csv):
    # The fixture's stations are metres from the robot base: with --known base nothing can explain
    # the data (sigma of metres). Issue 15: that is no calibration, exit 2 and nothing written; the
    # one line says why (not registered to the base frame) and what to do (remove --known base).
    status, out, err = _run(capsys, [meas_csv, "--known", "base", "-o", tmp_path / "r.json"])
    assert status == 2 and len(err.splitlines()) == 1, err
    assert "not a plausible calibration" in err and "remove --known base" in err and "registered" in err
    assert not (tmp_path / "r.json").exists()
    # Accepted on purpose: exit 0, loud warnings, marked in result.json.
    status, out, err = _run(capsys, [meas_csv, "--known", "base", "--accept-implausible", "-o", tmp_path / "r.json"])
    assert status == 0, err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["sigma"] > 100.0 and doc["plausible"] is False
    warn = [line for line in err.splitlines() if "registered" in line and "IMPLAUSIBLE" not in line]
    assert len(warn) == 1
    assert warn[0].startswith("python -m identify: warning: with --known base the fit leaves sigma ")
    assert warn[0][len("python -m identify: warning: "):] in doc["warnings"]


def test_validation_from_a_moved_tracker_is_flagged_and_same_campaign_is_not(tmp_path, capsys, kr270):
    # Same robot, tool and stations: held-out residuals are noise-sized, no warning. The same
    # configurations seen from another (unknown to the fit) station pose under the same id:
    # residuals of metres, which must not pass silently.
    rng = np.random.default_rng(52)
    dev = {n: 0.3 if u == "mm" else 0.02 for n, u in zip(kr270.parameter_names, kr270.parameter_units)}
    fit, _ = simulate_measurements(kr270, rng, n_configs=20, deviations=dev, tool_known=True)
    fit_path, same_path, moved_path = tmp_path / "fit.csv", tmp_path / "same.csv", tmp_path / "moved.csv"
    fit_path.write_text(measurements_to_csv(fit))
    status, _, _ = _run(capsys, [fit_path, "-o", tmp_path / "r.json"])
    assert status == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    R = rotation_from_vector(np.deg2rad(doc["stations"][0]["rotation"]))
    t = np.array(doc["stations"][0]["translation"])
    same, _ = simulate_measurements(kr270, rng, n_configs=6, deviations=dev, tool_known=True,
                                    stations=[(R, t)])
    moved, _ = simulate_measurements(kr270, rng, n_configs=6, deviations=dev, tool_known=True,
                                     stations=[(R, t + np.array([500.0, 0.0, 0.0]))])
    same_path.write_text(measurements_to_csv(same))
    moved_path.write_text(measurements_to_csv(moved))
    status, _, err = _run(capsys, [fit_path, "-o", tmp_path / "r1.json", "--validate", same_path])
    assert status == 0 and "validation residuals" not in err, err
    status, _, err = _run(capsys, [fit_path, "-o", tmp_path / "r2.json", "--validate", moved_path])
    assert status == 0
    assert re.search(r"warning: validation residuals .* unmoved tracker stations", err), err
