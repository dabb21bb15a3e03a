"""Contract audit, SPEC Units: mm and deg. A measurement file in metres, or with joints in radians,
is an error (SPEC v2, issue 13) naming the file and the flag that converts it; with the flag the
file is converted on reading and gives the mm/deg file's calibration."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from test_contract_support import interior_poses, run_cli, write_plan


@pytest.fixture(scope="module")
def meas(tmp_path_factory):
    d = tmp_path_factory.mktemp("units")
    doc = tomllib.loads((Path(model.__file__).parent / "robots" / "kr270.toml").read_text())
    write_plan(d / "plan.csv", interior_poses(doc, 18, np.random.default_rng(41)))
    assert doe_main(["simulate", str(d / "plan.csv"), "-o", str(d / "meas.csv"), "--seed", "6"]) == 0
    return d / "meas.csv"


def _rewrite(src, dst, columns, convert):
    lines = src.read_text().splitlines()
    header = next(ln for ln in lines if ln.startswith("config")).split(",")
    out = []
    for ln in lines:
        if ln.startswith("#") or ln.startswith("config"):
            out.append(ln)
            continue
        cells = ln.split(",")
        for c in columns:
            k = header.index(c)
            cells[k] = repr(convert(float(cells[k])))
        out.append(",".join(cells))
    dst.write_text("\n".join(out) + "\n")
    return dst


def _warnings(err):
    return [ln for ln in err.splitlines() if ": warning: " in ln]


def test_millimetres_and_degrees_give_no_unit_warning(meas, tmp_path, capsys):
    status, _, err = run_cli(identify_main, [meas, "-o", tmp_path / "r.json"], capsys)
    assert status == 0
    assert not [w for w in _warnings(err) if "metre" in w or "radian" in w], err


def _parameters(path):
    import json

    return {p["name"]: p["deviation"] for p in json.loads(path.read_text())["parameters"]}


@pytest.mark.parametrize("unit,per_mm", [("m", 1e-3), ("cm", 0.1), ("in", 1 / 25.4)])
def test_coordinates_in_another_unit_are_an_error_naming_the_flag_that_converts_them(meas, tmp_path, capsys,
                                                                                     unit, per_mm):
    path = _rewrite(meas, tmp_path / f"in_{unit}.csv", ["x", "y", "z"], lambda v: v * per_mm)
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    assert status == 2 and len(err.splitlines()) == 1, err
    assert f"in_{unit}.csv" in err and f"--length-unit {unit}" in err
    assert not (tmp_path / "r.json").exists()
    status, _, err = run_cli(identify_main, [path, "--length-unit", unit, "-o", tmp_path / "r.json"], capsys)
    assert status == 0, err
    assert run_cli(identify_main, [meas, "-o", tmp_path / "ref.json"], capsys)[0] == 0
    got, ref = _parameters(tmp_path / "r.json"), _parameters(tmp_path / "ref.json")
    # The converted file holds the same numbers up to the CSV's 17 significant digits.
    assert got == pytest.approx(ref, abs=1e-6)


def test_joints_in_radians_are_an_error_naming_angle_unit_rad(meas, tmp_path, capsys):
    path = _rewrite(meas, tmp_path / "in_radians.csv", [f"q{k}" for k in range(1, 7)], math.radians)
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    assert status == 2 and len(err.splitlines()) == 1, err
    assert "in_radians.csv" in err and "--angle-unit rad" in err
    status, _, err = run_cli(identify_main, [path, "--angle-unit", "rad", "-o", tmp_path / "r.json"], capsys)
    assert status == 0, err
    assert run_cli(identify_main, [meas, "-o", tmp_path / "ref.json"], capsys)[0] == 0
    assert _parameters(tmp_path / "r.json") == pytest.approx(_parameters(tmp_path / "ref.json"), abs=1e-6)
