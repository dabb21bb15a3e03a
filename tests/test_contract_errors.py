"""Contract audit, SPEC Errors: every user mistake of every command ends with exit status 2 and one
stderr line naming the file, line or parameter, no traceback, and no output file left behind.

Each case runs ``main([...])`` of the command's ``__main__`` in-process; outputs go to a fresh
directory whose listing (hidden temporaries included) must stay empty. The inputs are shared and
must stay untouched.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from model.__main__ import main as model_main
from test_contract_support import interior_poses, listing, run_cli, write_plan

MAINS = {"identify": identify_main, "doe": doe_main, "model": model_main}
PROGS = {"identify": "python -m identify", "doe": "python -m doe", "model": "python -m model"}


def _edit_cell(lines, line_no, column, value):
    """Copy of ``lines`` with cell ``column`` of 1-based file line ``line_no`` set to ``value``."""
    out = list(lines)
    cells = out[line_no - 1].split(",")
    cells[column] = value
    out[line_no - 1] = ",".join(cells)
    return out


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Valid and broken input files, shared by every case (read-only)."""
    d = tmp_path_factory.mktemp("inputs")
    import tomllib
    from pathlib import Path

    import model

    kr270 = tomllib.loads((Path(model.__file__).parent / "robots" / "kr270.toml").read_text())
    write_plan(d / "plan.csv", interior_poses(kr270, 18, np.random.default_rng(21)))
    assert doe_main(["simulate", str(d / "plan.csv"), "-o", str(d / "meas.csv"), "--seed", "1"]) == 0
    assert identify_main([str(d / "meas.csv"), "-o", str(d / "result.json")]) == 0
    meas = (d / "meas.csv").read_text().splitlines()
    header_no = next(i for i, ln in enumerate(meas, 1) if ln.startswith("config"))
    row = header_no + 4  # file line of the 4th data row
    w = lambda name, lines: (d / name).write_text("\n".join(lines) + "\n")  # noqa: E731
    w("bad_header.csv", _edit_cell(meas, header_no, 6, "qq6"))
    w("nan.csv", _edit_cell(meas, row, 8, "nan"))
    w("inf_joint.csv", _edit_cell(meas, row, 3, "inf"))
    w("text.csv", _edit_cell(meas, row, 9, "abc"))
    w("empty_cell.csv", _edit_cell(meas, row, 2, ""))
    w("point4.csv", _edit_cell(meas, row, 7, "4"))
    cells = meas[row - 1].split(",")
    w("config_joints.csv", _edit_cell(meas, row, 1, repr(float(cells[1]) + 1.0)))
    w("duplicate.csv", meas + [meas[row - 1]])
    w("short_row.csv", _edit_cell(meas, row, 10, "1.0,2.0"))
    w("header_only.csv", meas[:header_no])
    w("empty.csv", [])
    w("few.csv", meas[:header_no + 9])  # 3 configurations
    # planar2r with q2 = 0 everywhere: px1 and px2 only enter as px1 + px2.
    lines = ["config,q1,q2,point,x,y,z"]
    for i, q1 in enumerate((0.0, 30.0, 60.0, 90.0), 1):
        a = math.radians(q1)
        lines.append(f"{i},{q1},0,1,{1800 * math.cos(a)},{1800 * math.sin(a)},0")
    w("planar_straight.csv", lines)
    plan = (d / "plan.csv").read_text().splitlines()
    w("plan5.csv", [",".join(ln.split(",")[:6] + ln.split(",")[7:]) for ln in plan])
    w("plan_nan.csv", _edit_cell(plan, 4, 2, "nan"))
    w("plan_text.csv", _edit_cell(plan, 4, 2, "abc"))
    w("plan_repeats0.csv", _edit_cell(plan, 4, 7, "0"))
    w("plan_repeats_frac.csv", _edit_cell(plan, 4, 7, "1.5"))
    w("plan_limits.csv", _edit_cell(plan, 4, 2, "10"))  # q2 limits [-145, 0]
    w("plan_short.csv", plan[:3] + [",".join(plan[3].split(",")[:7])] + plan[4:])
    w("plan_empty.csv", [])
    w("plan_few.csv", plan[:4])
    (d / "bounds_order.toml").write_text("px1 = [1.0, 0.0]\n")
    (d / "bounds_name.toml").write_text("zz1 = [-1.0, 1.0]\n")
    (d / "bounds_syntax.toml").write_text("px1 = [-1.0,\n")
    (d / "bounds_text.toml").write_text("px1 = ['a', 1.0]\n")
    q0 = plan[1].split(",")[1:7]
    (d / "targets.csv").write_text("q1,q2,q3,q4,q5,q6\n" + ",".join(q0) + "\n")
    (d / "targets_nan.csv").write_text("q1,q2,q3,q4,q5,q6\n" + ",".join(q0) + "\nnan,-10,0,0,0,0\n")
    (d / "targets_text.csv").write_text("q1,q2,q3,q4,q5,q6\n" + ",".join(q0) + "\n0,-10,x,0,0,0\n")
    (d / "targets_limits.csv").write_text("q1,q2,q3,q4,q5,q6\n" + ",".join(q0) + "\n0,10,0,0,0,0\n")
    (d / "targets_joints.csv").write_text("q1,q2\n0,-10\n")
    (d / "targets_norows.csv").write_text("q1,q2,q3,q4,q5,q6\n")
    (d / "garbage.json").write_text("{not json")
    doc = json.loads((d / "result.json").read_text())
    (d / "no_robot.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "robot"}))
    (d / "no_covariance.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "covariance"}))
    (d / "list.json").write_text("[1, 2]")
    (d / "robot_bad_key.toml").write_text((Path(model.__file__).parent / "robots" / "planar2r.toml")
                                          .read_text().replace('T = "Tx", value = 800.0',
                                                               'T = "Tw", value = 800.0'))
    (d / "no_chain.toml").write_text("schema_version = 1\nname = 'x'\n")
    lines = [ln for ln in meas if not ln.startswith("#")]
    w("station_s9.csv", [lines[0] + ",station"] + [ln + ",S9" for ln in lines[1:]])
    (d / "adir").mkdir()
    (d / "schema2.json").write_text(json.dumps(dict(doc, schema_version=2)))
    (d / "no_tool_points.json").write_text(json.dumps(dict(doc, tool_points=[])))
    (d / "estimate_text.json").write_text(json.dumps(dict(doc, parameters=[dict(p, estimate="x") if p["name"] == "px2"
                                                                          else p for p in doc["parameters"]])))
    return d


# (command, argv with {in} for the inputs and {out} for the output directory, words the message names)
CASES = [
    # python -m identify
    ("identify", "{in}/missing.csv -o {out}/r.json", ["missing.csv"]),
    ("identify", "{in}/bad_header.csv -o {out}/r.json", ["bad_header.csv:3", "q6"]),
    ("identify", "{in}/nan.csv -o {out}/r.json", ["nan.csv:7", "x"]),
    ("identify", "{in}/inf_joint.csv -o {out}/r.json", ["inf_joint.csv:7", "q3"]),
    ("identify", "{in}/text.csv -o {out}/r.json", ["text.csv:7", "y", "abc"]),
    ("identify", "{in}/empty_cell.csv -o {out}/r.json", ["empty_cell.csv:7", "q2"]),
    ("identify", "{in}/point4.csv -o {out}/r.json", ["point4.csv:7", "point"]),
    ("identify", "{in}/config_joints.csv -o {out}/r.json", ["config_joints.csv:8", "line 7", "q1"]),
    ("identify", "{in}/duplicate.csv -o {out}/r.json", ["duplicate.csv:", "twice"]),
    ("identify", "{in}/short_row.csv -o {out}/r.json", ["short_row.csv:7", "cells"]),
    ("identify", "{in}/header_only.csv -o {out}/r.json", ["header_only.csv"]),
    ("identify", "{in}/empty.csv -o {out}/r.json", ["empty.csv"]),
    ("identify", "{in}/meas.csv --robot planar2r -o {out}/r.json", ["meas.csv:3", "planar2r"]),
    ("identify", "{in}/meas.csv --robot nosuch -o {out}/r.json", ["nosuch"]),
    ("identify", "{in}/meas.csv --robot {in}/robot_bad_key.toml -o {out}/r.json", ["robot_bad_key.toml", "T"]),
    ("identify", "{in}/meas.csv --robot {in}/no_chain.toml -o {out}/r.json", ["no_chain.toml", "chain"]),
    ("identify", "{in}/meas.csv --fix px1,zz9 -o {out}/r.json", ["zz9"]),
    ("identify", "{in}/meas.csv --known foo -o {out}/r.json", ["--known", "foo"]),
    ("identify", "{in}/meas.csv --tracker-noise 1,2 -o {out}/r.json", ["--tracker-noise"]),
    ("identify", "{in}/meas.csv --tracker-noise=-1,0,0 -o {out}/r.json", ["--tracker-noise"]),
    ("identify", "{in}/meas.csv --tracker-noise 0.01,0,0 -o {out}/r.json", ["--tracker-noise"]),
    ("identify", "{in}/meas.csv --tracker-noise a,b,c -o {out}/r.json", ["--tracker-noise"]),
    ("identify", "{in}/meas.csv --bounds {in}/missing.toml -o {out}/r.json", ["missing.toml"]),
    ("identify", "{in}/meas.csv --bounds {in}/bounds_order.toml -o {out}/r.json", ["bounds_order.toml", "px1"]),
    ("identify", "{in}/meas.csv --bounds {in}/bounds_name.toml -o {out}/r.json", ["bounds_name.toml", "zz1"]),
    ("identify", "{in}/meas.csv --bounds {in}/bounds_syntax.toml -o {out}/r.json", ["bounds_syntax.toml"]),
    ("identify", "{in}/meas.csv --bounds {in}/bounds_text.toml -o {out}/r.json", ["bounds_text.toml", "px1"]),
    ("identify", "{in}/few.csv -o {out}/r.json", ["few.csv", "px1", "phiz5"]),
    ("identify", "{in}/planar_straight.csv --robot planar2r -o {out}/r.json",
     ["planar_straight.csv", "px1", "px2"]),
    ("identify", "{in}/meas.csv -o {out}/nodir/r.json", ["nodir"]),
    ("identify", "{in}/meas.csv -o {in}/adir", ["adir", "directory"]),
    ("identify", "{in}/meas.csv --validate {in}/missing.csv -o {out}/r.json", ["missing.csv"]),
    ("identify", "{in}/meas.csv --validate {in}/nan.csv -o {out}/r.json", ["nan.csv:7"]),
    ("identify", "{in}/meas.csv --validate {in}/station_s9.csv -o {out}/r.json", ["station_s9.csv", "S9"]),
    ("identify", "{in}/meas.csv --qp-solver nosuch -o {out}/r.json", ["nosuch"]),
    ("identify", "{in}/meas.csv --sampling=-3 -o {out}/r.json", ["--sampling"]),
    # python -m identify compensate
    ("identify", "compensate {in}/targets.csv --result {in}/missing.json -o {out}/o.csv", ["missing.json"]),
    ("identify", "compensate {in}/targets.csv --result {in}/garbage.json -o {out}/o.csv", ["garbage.json"]),
    ("identify", "compensate {in}/targets.csv --result {in}/meas.csv -o {out}/o.csv", ["meas.csv"]),
    ("identify", "compensate {in}/targets.csv --result {in}/list.json -o {out}/o.csv", ["list.json"]),
    ("identify", "compensate {in}/targets.csv --result {in}/no_robot.json -o {out}/o.csv",
     ["no_robot.json", "robot"]),
    ("identify", "compensate {in}/targets.csv --result {in}/no_covariance.json -o {out}/o.csv",
     ["no_covariance.json", "covariance"]),
    ("identify", "compensate {in}/missing.csv --result {in}/result.json -o {out}/o.csv", ["missing.csv"]),
    ("identify", "compensate {in}/targets_nan.csv --result {in}/result.json -o {out}/o.csv",
     ["targets_nan.csv:3"]),
    ("identify", "compensate {in}/targets_text.csv --result {in}/result.json -o {out}/o.csv",
     ["targets_text.csv:3"]),
    ("identify", "compensate {in}/targets_limits.csv --result {in}/result.json -o {out}/o.csv",
     ["targets_limits.csv:3", "q2"]),
    ("identify", "compensate {in}/targets_joints.csv --result {in}/result.json -o {out}/o.csv",
     ["targets_joints.csv:1", "q3"]),
    ("identify", "compensate {in}/targets_norows.csv --result {in}/result.json -o {out}/o.csv",
     ["targets_norows.csv"]),
    ("identify", "compensate {in}/targets.csv --result {in}/result.json -o {out}/nodir/o.csv", ["nodir"]),
    ("identify", "compensate {in}/targets.csv --result {in}/result.json -o {in}/adir", ["adir"]),
    ("identify", "compensate {in}/targets.csv --result {in}/schema2.json -o {out}/o.csv",
     ["schema2.json", "schema_version"]),
    ("identify", "compensate {in}/targets.csv --result {in}/no_tool_points.json -o {out}/o.csv",
     ["no_tool_points.json", "tool_points"]),
    ("identify", "compensate {in}/targets.csv --result {in}/estimate_text.json -o {out}/o.csv",
     ["estimate_text.json", "px2", "estimate"]),
    # python -m doe simulate
    ("doe", "simulate {in}/missing.csv -o {out}/m.csv --truth {out}/t.json", ["missing.csv"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --robot nosuch", ["nosuch"]),
    ("doe", "simulate {in}/plan5.csv -o {out}/m.csv --truth {out}/t.json", ["plan5.csv:1", "q6"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --robot planar2r", ["plan.csv:1", "planar2r"]),
    ("doe", "simulate {in}/plan_nan.csv -o {out}/m.csv --truth {out}/t.json", ["plan_nan.csv:4"]),
    ("doe", "simulate {in}/plan_text.csv -o {out}/m.csv", ["plan_text.csv:4"]),
    ("doe", "simulate {in}/plan_repeats0.csv -o {out}/m.csv", ["plan_repeats0.csv:4", "repeats"]),
    ("doe", "simulate {in}/plan_repeats_frac.csv -o {out}/m.csv", ["plan_repeats_frac.csv:4", "repeats"]),
    ("doe", "simulate {in}/plan_limits.csv -o {out}/m.csv --truth {out}/t.json", ["plan_limits.csv", "pose 3"]),
    ("doe", "simulate {in}/plan_short.csv -o {out}/m.csv", ["plan_short.csv:4"]),
    ("doe", "simulate {in}/plan_empty.csv -o {out}/m.csv", ["plan_empty.csv"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --truth {out}/t.json --sigma=-1", ["--sigma"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --sigma nan", ["--sigma"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --truth {out}/t.json --missing 1", ["--missing"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --missing=-0.1", ["--missing"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --missing nan", ["--missing"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --tracker-noise 1,2", ["--tracker-noise"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --tracker-noise=-1,0,0", ["--tracker-noise"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --tracker-noise nan,0,0", ["--tracker-noise"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --deviation-std 1", ["--deviation-std"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --deviation-std=-1,0", ["--deviation-std"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --stations 0", ["--stations"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --stations 100", ["--stations"]),
    ("doe", "simulate {in}/plan.csv -o {out}/nodir/m.csv", ["nodir"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --truth {out}/nodir/t.json", ["nodir"]),
    ("doe", "simulate {in}/plan.csv -o {out}/m.csv --truth {out}/m.csv", ["m.csv", "same file"]),
    ("doe", "simulate {in}/plan.csv -o {in}/plan.csv", ["plan.csv", "plan being read"]),
    # python -m doe evaluate
    ("doe", "evaluate {in}/missing.csv --report {out}/e.json", ["missing.csv"]),
    ("doe", "evaluate {in}/plan.csv --robot nosuch --report {out}/e.json", ["nosuch"]),
    ("doe", "evaluate {in}/plan5.csv --report {out}/e.json", ["plan5.csv:1"]),
    ("doe", "evaluate {in}/plan_nan.csv --report {out}/e.json", ["plan_nan.csv:4"]),
    ("doe", "evaluate {in}/plan_limits.csv --report {out}/e.json", ["plan_limits.csv"]),
    ("doe", "evaluate {in}/plan.csv --fix zz1 --report {out}/e.json", ["zz1"]),
    ("doe", "evaluate {in}/plan.csv --known foo --report {out}/e.json", ["--known"]),
    ("doe", "evaluate {in}/plan.csv --test-pose=1,2,3 --report {out}/e.json", ["--test-pose", "6"]),
    ("doe", "evaluate {in}/plan.csv --test-pose=a,b,c,d,e,f --report {out}/e.json", ["--test-pose"]),
    ("doe", "evaluate {in}/plan.csv --test-pose=nan,-10,0,0,0,0 --report {out}/e.json", ["--test-pose"]),
    ("doe", "evaluate {in}/plan.csv --test-pose=0,10,0,0,0,0 --report {out}/e.json", ["test pose", "q2"]),
    ("doe", "evaluate {in}/plan.csv --sigma=-1 --report {out}/e.json", ["--sigma"]),
    ("doe", "evaluate {in}/plan.csv --sigma nan --report {out}/e.json", ["--sigma"]),
    ("doe", "evaluate {in}/plan.csv --trials=-1 --report {out}/e.json", ["--trials"]),
    ("doe", "evaluate {in}/plan.csv --report {out}/nodir/e.json", ["nodir"]),
    ("doe", "evaluate {in}/plan.csv --report {in}/adir", ["adir"]),
    ("doe", "evaluate {in}/plan_few.csv --report {out}/e.json", ["cannot identify"]),
    # python -m model
    ("model", "show nosuch", ["nosuch"]),
    ("model", "show {in}/missing.toml", ["missing.toml"]),
    ("model", "show {in}/no_chain.toml", ["no_chain.toml", "chain"]),
    ("model", "show {in}/robot_bad_key.toml", ["robot_bad_key.toml"]),
    ("model", "show {in}/bounds_syntax.toml", ["bounds_syntax.toml"]),
    ("model", "reduce {in}/missing.toml -o {out}/r.toml", ["missing.toml"]),
    ("model", "reduce {in}/no_chain.toml -o {out}/r.toml", ["no_chain.toml"]),
    ("model", "reduce {in}/bounds_syntax.toml -o {out}/r.toml", ["bounds_syntax.toml"]),
]


def _argv(template, inputs, out):
    return template.format(**{"in": inputs, "out": out}).split()


def check_user_error(main, prog, argv, names, capsys, out_dir, inputs=None):
    """Exit 2, exactly one stderr line '<prog>...: error: ...' naming ``names``, nothing written."""
    before = listing(inputs) if inputs is not None else None
    status, _, err = run_cli(main, argv, capsys)
    assert status == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(prog) and ": error: " in lines[0], lines[0]
    for name in names:
        assert name in lines[0], (name, lines[0])
    assert listing(out_dir) == []
    if inputs is not None:
        assert listing(inputs) == before


@pytest.mark.parametrize("command,template,names", CASES, ids=[f"{c} {t}" for c, t, _ in CASES])
def test_user_mistake_is_one_line_exit_2_and_writes_nothing(command, template, names, inputs, tmp_path,
                                                            capsys):
    check_user_error(MAINS[command], PROGS[command], _argv(template, inputs, tmp_path), names, capsys,
                     tmp_path, inputs)


def test_simulate_truth_naming_a_directory_leaves_no_measurement_file(inputs, tmp_path, capsys):
    check_user_error(doe_main, PROGS["doe"], _argv("simulate {in}/plan.csv -o {out}/m.csv --truth {in}/adir",
                                                   inputs, tmp_path), ["adir"], capsys, tmp_path)


def test_evaluate_unidentifiable_plan_names_file_and_parameters(inputs, tmp_path, capsys):
    check_user_error(doe_main, PROGS["doe"], _argv("evaluate {in}/plan_few.csv", inputs, tmp_path),
                     ["plan_few.csv", "px1"], capsys, tmp_path)


@pytest.mark.parametrize("argv", ["identify --robot", "identify", "doe simulate {in}/plan.csv",
                                  "doe evaluate {in}/plan.csv --trials x", "doe nosuch", "model"])
def test_malformed_flags_are_one_line_usage_errors(argv, inputs, tmp_path, capsys):
    # SPEC, Errors: one line on stderr, exit 2 -- argparse's two-line usage block is not that.
    command, *rest = _argv(argv, inputs, tmp_path)
    with pytest.raises(SystemExit) as e:
        MAINS[command](rest)
    assert e.value.code == 2
    _, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1 and ": error: " in lines[0] and "-h" in lines[0], err
    assert "Traceback" not in err
    assert listing(tmp_path) == []


@pytest.mark.parametrize("argv,names", [
    (["-m", "identify", "{in}/nan.csv", "-o", "{out}/r.json"], ["nan.csv:7"]),
    (["-m", "doe", "simulate", "{in}/plan_limits.csv", "-o", "{out}/m.csv"], ["plan_limits.csv"]),
])
def test_real_entry_points_print_one_line_and_no_traceback(argv, names, inputs, tmp_path):
    argv = [a.format(**{"in": inputs, "out": tmp_path}) for a in argv]
    p = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert len(p.stderr.splitlines()) == 1, p.stderr
    assert all(n in p.stderr for n in names), p.stderr
    assert listing(tmp_path) == []


def test_measurement_file_with_a_utf8_bom_is_read(inputs, tmp_path, capsys):
    """Spreadsheet exports often start with a byte-order mark; it is not part of the first comment/header."""
    path = tmp_path / "bom.csv"
    path.write_text((inputs / "meas.csv").read_text(), encoding="utf-8-sig")
    status, _, err = run_cli(identify_main, [path, "-o", tmp_path / "r.json"], capsys)
    assert status == 0, err
    ref = tmp_path / "ref.json"
    assert run_cli(identify_main, [inputs / "meas.csv", "-o", ref], capsys)[0] == 0
    a, b = json.loads((tmp_path / "r.json").read_text()), json.loads(ref.read_text())
    assert a["parameters"] == b["parameters"]


def test_failed_run_leaves_an_existing_output_untouched(inputs, tmp_path, capsys):
    """Whole or not at all: a previous result.json survives a run that fails late (identifiability)."""
    out = tmp_path / "r.json"
    out.write_text("previous\n")
    status, _, err = run_cli(identify_main, [inputs / "few.csv", "-o", out], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "few.csv" in err
    assert out.read_text() == "previous\n" and listing(tmp_path) == ["r.json"]
