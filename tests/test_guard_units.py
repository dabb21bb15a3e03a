"""Issue 13, "Unit mistakes are errors": joints in radians (plans, candidates, targets, also one row,
and --test-pose) are exit 2 naming --angle-unit rad, checked before anything else; with the flag they
are converted on reading; an explicit --angle-unit deg silences the check (a home target of small
angles is legitimate). Planar2r and one kr270 target, in-process."""

import json
import math

import numpy as np
import pytest

from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from model.units import InputUnits
from test_contract_support import listing, run_cli

PLAN_DEG = "pose,q1,q2,repeats\n1,-60,30,1\n2,10,80,1\n3,70,-40,1\n4,130,20,1\n"


def _plan_rad():
    lines = PLAN_DEG.splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        c = ln.split(",")
        out.append(",".join([c[0], repr(math.radians(float(c[1]))), repr(math.radians(float(c[2]))), c[3]]))
    return "\n".join(out) + "\n"


def _one_line_error(status, err, *words):
    assert status == 2 and len(err.splitlines()) == 1 and ": error: " in err, err
    for w in words:
        assert w in err, (w, err)


@pytest.mark.parametrize("argv", [
    ["design", "--robot", "planar2r", "--test-pose=-0.785398,0.349066", "--measurements", "2",
     "--candidates", "50"],
    ["evaluate", "{plan}", "--robot", "planar2r", "--test-pose=-0.785398,0.349066"],
])
def test_test_pose_in_radians_is_an_error_before_anything_else(argv, tmp_path, capsys):
    # Used to be answered "near a singularity" or "outside the box" (issue 15).
    (tmp_path / "plan.csv").write_text(PLAN_DEG)
    argv = [a.format(plan=tmp_path / "plan.csv") for a in argv] + ["-o" if argv[0] == "design" else "--report",
                                                                   str(tmp_path / "out" / "x")]
    (tmp_path / "out").mkdir()
    status, _, err = run_cli(doe_main, argv, capsys)
    _one_line_error(status, err, "--test-pose", "--angle-unit rad")
    assert listing(tmp_path / "out") == []


def test_plan_in_radians_with_angle_unit_rad_evaluates_as_in_degrees(tmp_path, capsys):
    (tmp_path / "deg.csv").write_text(PLAN_DEG)
    (tmp_path / "rad.csv").write_text(_plan_rad())
    status, _, err = run_cli(doe_main, ["evaluate", tmp_path / "rad.csv", "--robot", "planar2r"], capsys)
    _one_line_error(status, err, "rad.csv", "--angle-unit rad")
    for name, extra in (("deg", []), ("rad", ["--angle-unit", "rad", "--test-pose=-0.785398163,0.34906585"])):
        assert run_cli(doe_main, ["evaluate", tmp_path / f"{name}.csv", "--robot", "planar2r",
                                  "--report", tmp_path / f"{name}.json", *extra], capsys)[0] == 0
    rho = [json.loads((tmp_path / f"{n}.json").read_text())["rho0"] for n in ("deg", "rad")]
    assert rho[1] == pytest.approx(rho[0], rel=1e-8)


def test_explicit_angle_unit_deg_silences_the_radians_check_of_a_small_home_target(tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text(PLAN_DEG)
    meas, result = tmp_path / "m.csv", tmp_path / "r.json"
    assert run_cli(doe_main, ["simulate", plan, "--robot", "planar2r", "-o", meas, "--seed", "3"], capsys)[0] == 0
    assert run_cli(identify_main, [meas, "--robot", "planar2r", "-o", result], capsys)[0] == 0
    home = tmp_path / "home.csv"
    home.write_text("q1,q2\n1.5,-2.0\n")             # one row, small angles, really in degrees
    status, _, err = run_cli(identify_main, ["compensate", home, "--result", result, "--position-only"], capsys)
    _one_line_error(status, err, "home.csv", "--angle-unit rad", "--angle-unit deg")
    status, out, err = run_cli(identify_main, ["compensate", home, "--result", result, "--position-only",
                                               "--angle-unit", "deg"], capsys)
    assert status == 0, err
    assert out.splitlines()[0] == "q1,q2,error,dq_max,status" and out.splitlines()[1].endswith(",ok")


def test_input_units_convert_revolute_angles_and_prismatic_lengths():
    # Conversion factors by definition: 1 rad = 180/pi deg, 1 in = 25.4 mm; prismatic joints are lengths.
    class Gantry:
        joint_types = ("prismatic", "revolute")
        n_joints = 2

    q = InputUnits(length="in", angle="rad").joints_to_spec([[2.0, math.pi / 2]], Gantry())
    np.testing.assert_allclose(q, [[50.8, 90.0]], rtol=1e-15)
    np.testing.assert_allclose(InputUnits(length="cm").lengths_to_spec([1.0, 2.0, 3.0]), [10.0, 20.0, 30.0])


def test_compare_reads_measurements_with_the_unit_flags(tmp_path, capsys):
    # identify compare reads a measurement file too: metres are an error naming --length-unit m.
    from identify.measurements import measurements_to_csv, read_measurements

    plan = tmp_path / "plan.csv"
    plan.write_text(PLAN_DEG)
    meas = tmp_path / "m.csv"
    assert run_cli(doe_main, ["simulate", plan, "--robot", "planar2r", "-o", meas], capsys)[0] == 0
    import model
    from dataclasses import replace

    m = read_measurements(meas, model.load_robot("planar2r"))
    metres = tmp_path / "m_in_m.csv"
    metres.write_text(measurements_to_csv(replace(m, xyz=m.xyz / 1000.0)))
    status, _, err = run_cli(identify_main, ["compare", metres, "--robot", "planar2r", "-o", tmp_path / "c.json"],
                             capsys)
    _one_line_error(status, err, "m_in_m.csv", "--length-unit m")
    assert not (tmp_path / "c.json").exists()
