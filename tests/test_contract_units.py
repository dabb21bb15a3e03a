"""Contract audit, SPEC Units: mm and deg. A measurement file in metres, or with joints in radians,
is warned about on stderr (issue 3), naming the file, instead of a silently wrong answer."""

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


def test_coordinates_in_metres_are_warned_about(meas, tmp_path, capsys):
    path = _rewrite(meas, tmp_path / "in_metres.csv", ["x", "y", "z"], lambda v: v / 1000.0)
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    warned = [w for w in _warnings(err) if "metre" in w]
    assert len(warned) == 1 and "in_metres.csv" in warned[0] and "mm" in warned[0], err
    assert "Traceback" not in err


def test_joints_in_radians_are_warned_about(meas, tmp_path, capsys):
    path = _rewrite(meas, tmp_path / "in_radians.csv", [f"q{k}" for k in range(1, 7)], math.radians)
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    warned = [w for w in _warnings(err) if "radian" in w]
    assert len(warned) == 1 and "in_radians.csv" in warned[0] and "degree" in warned[0], err
    assert "Traceback" not in err
