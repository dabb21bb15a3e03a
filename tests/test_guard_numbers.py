"""Issue 15 / 13, "Values that break the program": every number is validated on entry (finite, in a
physically sensible range) with one stderr line naming the key or flag, exit 2, no traceback, no
RuntimeWarning, nothing written. Also: a 45 MB single-line file, --sampling 1, a duplicate q1 column,
doe simulate with another robot's plan. In-process ``main([...])`` on small planar2r/kr270 inputs."""

import warnings
from pathlib import Path

import pytest

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from model.__main__ import main as model_main
from test_contract_support import listing, run_cli

ROBOTS = Path(model.__file__).parent / "robots"
PLANAR_PLAN = "pose,q1,q2,repeats\n1,-60,30,1\n2,10,80,1\n3,70,-40,1\n4,130,20,1\n"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("numbers")
    planar = (ROBOTS / "planar2r.toml").read_text()
    (d / "limits.toml").write_text(planar.replace("limits = [-180.0, 180.0]", "limits = [-1e308, 1e308]"))
    (d / "link.toml").write_text(planar.replace("value = 1000.0", "value = 1e308"))
    (d / "plan.csv").write_text(PLANAR_PLAN)
    assert doe_main(["simulate", str(d / "plan.csv"), "--robot", "planar2r", "-o", str(d / "m.csv")]) == 0
    assert identify_main([str(d / "m.csv"), "--robot", "planar2r", "-o", str(d / "r.json")]) == 0
    lines = (d / "m.csv").read_text().splitlines()
    row = next(i for i, ln in enumerate(lines) if ln.startswith("config")) + 2
    cells = lines[row].split(",")
    cells[4] = "1e308"                                        # x of the second data row
    (d / "coordinate.csv").write_text("\n".join(lines[:row] + [",".join(cells)] + lines[row + 1:]) + "\n")
    (d / "joint.csv").write_text(PLANAR_PLAN.replace("10,80", "1e308,80"))
    (d / "dup_q1.csv").write_text("q1,q2,q1\n10,20,30\n")
    (d / "bounds.toml").write_text("px1 = [1e300, 1e308]\n")
    (d / "kr_plan.csv").write_text("pose,q1,q2,q3,q4,q5,q6,repeats\n1,0,-90,90,0,45,0,1\n")
    (d / "huge.csv").write_text("7" * 45_000_000)                # 45 MB, one line, no newline
    (d / "long_line.csv").write_text("q1,q2\n" + "1" * 200_000 + "\n")  # past the csv field limit
    return d


# (main, argv template, words the one error line names)
CASES = [
    (model_main, "show {d}/limits.toml", ["limits.toml", "chain[0].limits[0]", "not physically sensible"]),
    (doe_main, "design --robot {d}/limits.toml -o {out}/p.csv --report {out}/d.json", ["chain[0].limits"]),
    (model_main, "show {d}/link.toml", ["link.toml", "chain[1].value", "mm"]),
    (identify_main, "{d}/coordinate.csv --robot planar2r -o {out}/r.json", ["coordinate.csv", "x = 1e+308"]),
    (doe_main, "design --robot planar2r --sigma 1e308 -o {out}/p.csv --report {out}/d.json", ["--sigma"]),
    (doe_main, "evaluate {d}/plan.csv --robot planar2r --sigma 1e308 --report {out}/e.json", ["--sigma"]),
    (doe_main, "simulate {d}/plan.csv --robot planar2r --sigma 1e308 -o {out}/m.csv", ["--sigma"]),
    (doe_main, "simulate {d}/plan.csv --robot planar2r --deviation-std 1e308,1e308 -o {out}/m.csv",
     ["--deviation-std", "not physically sensible"]),
    (doe_main, "simulate {d}/plan.csv --robot planar2r --tracker-noise 1e308,0.01,1 -o {out}/m.csv",
     ["--tracker-noise"]),
    (identify_main, "{d}/m.csv --robot planar2r --tracker-noise 1e308,0.01,1 -o {out}/r.json", ["--tracker-noise"]),
    (doe_main, "design --robot planar2r --target-rho0 1e308 -o {out}/p.csv --report {out}/d.json",
     ["--target-rho0"]),
    (doe_main, "evaluate {d}/plan.csv --robot planar2r --test-pose=1e308,0 --report {out}/e.json", ["--test-pose"]),
    (doe_main, "evaluate {d}/joint.csv --robot planar2r --report {out}/e.json", ["joint.csv", "q1 = 1e+308"]),
    (identify_main, "{d}/huge.csv --robot planar2r -o {out}/r.json", ["huge.csv:1", "not a CSV"]),
    (identify_main, "compensate {d}/long_line.csv --result {d}/r.json -o {out}/c.csv", ["long_line.csv:2"]),
    (doe_main, "design --robot planar2r --candidates-file {d}/long_line.csv -o {out}/p.csv --report {out}/d.json",
     ["long_line.csv:2", "not a CSV"]),
    (identify_main, "{d}/m.csv --robot planar2r --sampling 1 -o {out}/r.json", ["--sampling 1", "40"]),
    (identify_main, "{d}/m.csv --robot planar2r --bounds {d}/bounds.toml -o {out}/r.json",
     ["bounds.toml", "px1", "not physically sensible"]),   # was a SolverError traceback
    (doe_main, "design --robot planar2r --candidates-file {d}/dup_q1.csv -o {out}/p.csv --report {out}/d.json",
     ["dup_q1.csv:1", "'q1' appears twice"]),
    # Another robot's plan: refused before any output exists (-o and --truth both untouched).
    (doe_main, "simulate {d}/kr_plan.csv --robot planar2r -o {out}/m.csv --truth {out}/t.json",
     ["kr_plan.csv:1", "planar2r"]),
]


@pytest.mark.parametrize("main,template,words", CASES, ids=[t.split(" -o")[0] for _, t, _ in CASES])
def test_bad_number_or_file_is_one_line_exit_2_and_writes_nothing(main, template, words, inputs, tmp_path,
                                                                  capsys):
    argv = template.format(d=inputs, out=tmp_path).split()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)   # no overflow or NaN on the way to the message
        status, out, err = run_cli(main, argv, capsys)
    assert status == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and ": error: " in lines[0] and "Traceback" not in err, err
    assert len(lines[0]) < 600, lines[0][:600]                # the message names, it does not echo 45 MB
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert listing(tmp_path) == []


def test_duplicate_q1_column_in_targets_is_refused(inputs, capsys):
    # Used to be overwritten silently by the last q1 column.
    result = inputs / "r.json"
    status, out, err = run_cli(identify_main, ["compensate", inputs / "dup_q1.csv", "--result", result,
                                               "--position-only"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "'q1' appears twice" in err and out == "", err
    cartesian = inputs / "dup_x.csv"
    cartesian.write_text("x,y,z,rx,ry,rz,x\n1500,0,1000,0,0,0,1400\n")
    status, out, err = run_cli(identify_main, ["compensate", cartesian, "--result", result], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "'x' appears twice" in err and out == "", err


def test_sensible_large_values_still_pass(inputs, tmp_path, capsys):
    # The ranges are generous: a 3 m link, +-540 deg joint limits, sigma 1 mm are legal.
    planar = (ROBOTS / "planar2r.toml").read_text()
    robot = tmp_path / "big.toml"
    robot.write_text(planar.replace("value = 1000.0", "value = 3000.0")
                     .replace("limits = [-180.0, 180.0]", "limits = [-540.0, 540.0]", 1))
    assert run_cli(model_main, ["show", robot], capsys)[0] == 0
    assert run_cli(doe_main, ["evaluate", inputs / "plan.csv", "--robot", robot, "--sigma", "1"], capsys)[0] == 0


def test_a_numerical_failure_is_one_line_without_traceback(inputs, tmp_path, capsys, monkeypatch):
    # A backend failure with no fallback (SolverError) is not the user's mistake: status 1, one line.
    import identify.identification as identification
    from model.errors import SolverError

    def failing(*args, **kwargs):
        raise SolverError("QP solver 'clarabel' found no solution of a bounded least-squares step")

    monkeypatch.setattr(identification, "identify", failing)
    status, _, err = run_cli(identify_main, [inputs / "m.csv", "--robot", "planar2r", "-o", tmp_path / "r.json"],
                             capsys)
    assert status == 1 and len(err.splitlines()) == 1 and "clarabel" in err and "Traceback" not in err, err
    assert listing(tmp_path) == []
