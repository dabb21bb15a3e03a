"""Issue 15, "Outputs that destroy inputs": every command refuses an output that is one of its
inputs (same file after resolving links), writes through symbolic links, writes non-regular files
(devices) in place, and answers a full stdout with one stderr line; a failed ``--plots`` write
leaves nothing behind. Small planar2r data, in-process ``main([...])`` (one subprocess for the real
``> /dev/full``)."""

import errno
import io
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

import model
from doe.__main__ import main as doe_main
from identify.__main__ import main as identify_main
from model.__main__ import main as model_main
from test_contract_support import listing, run_cli

PLAN = "pose,q1,q2,repeats\n1,-60,30,1\n2,10,80,1\n3,70,-40,1\n4,130,20,1\n5,-150,-100,1\n6,40,150,1\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("guard_outputs")
    (d / "plan.csv").write_text(PLAN)
    assert doe_main(["simulate", str(d / "plan.csv"), "--robot", "planar2r", "-o", str(d / "m.csv"),
                     "--seed", "1"]) == 0
    assert doe_main(["simulate", str(d / "plan.csv"), "--robot", "planar2r", "-o", str(d / "v.csv"),
                     "--seed", "2"]) == 0
    assert identify_main([str(d / "m.csv"), "--robot", "planar2r", "-o", str(d / "r.json")]) == 0
    (d / "t.csv").write_text("q1,q2\n10,20\n30,40\n")
    text = (Path(model.__file__).parent / "robots" / "planar2r.toml").read_text()
    (d / "s.toml").write_text(text.replace(', param = "px1"', "").replace(', param = "px2"', ""))
    return d


def _snapshot(d):
    return {p: (d / p).read_bytes() for p in listing(d) if (d / p).is_file()}


# The audit's commands (issue 15), each naming an input as its output: exit 2, nothing touched.
SAME_FILE = [
    (identify_main, "{d}/m.csv --robot planar2r -o {d}/m.csv", "-o"),
    (identify_main, "{d}/m.csv --robot planar2r --validate {d}/v.csv -o {d}/v.csv", "-o"),
    (identify_main, "{d}/m.csv --robot planar2r -o {d}/link_to_m.csv", "-o"),  # same file via a link
    (doe_main, "evaluate {d}/plan.csv --robot planar2r --report {d}/plan.csv", "--report"),
    (doe_main, "design --robot planar2r --candidates-file {d}/t.csv -o {d}/t.csv --report {d}/x.json", "-o"),
    (doe_main, "design --robot planar2r --candidates-file {d}/t.csv -o {d}/x.csv --report {d}/t.csv", "--report"),
    (doe_main, "simulate {d}/plan.csv --robot planar2r -o {d}/x.csv --truth {d}/plan.csv", "--truth"),
    (model_main, "reduce {d}/s.toml -o {d}/s.toml", "-o"),
    (identify_main, "compensate {d}/t.csv --result {d}/r.json -o {d}/r.json --position-only", "-o"),
    (identify_main, "compensate {d}/t.csv --result {d}/r.json -o {d}/t.csv --position-only", "-o"),
]


@pytest.mark.parametrize("main,template,flag", SAME_FILE, ids=[t for _, t, _ in SAME_FILE])
def test_output_that_is_an_input_is_refused_and_nothing_is_touched(main, template, flag, files, capsys):
    link = files / "link_to_m.csv"
    if not link.is_symlink():
        link.symlink_to(files / "m.csv")
    before = _snapshot(files)
    status, _, err = run_cli(main, template.format(d=files).split(), capsys)
    assert status == 2 and len(err.splitlines()) == 1, err
    assert f"{flag} " in err and "being read" in err and "Traceback" not in err
    assert _snapshot(files) == before


def test_output_through_a_symlink_writes_its_target_and_keeps_the_link(files, tmp_path, capsys):
    target = tmp_path / "real.json"
    target.write_text("old\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    status, _, err = run_cli(identify_main, [files / "m.csv", "--robot", "planar2r", "-o", link], capsys)
    assert status == 0, err
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("{") and listing(tmp_path) == ["link.json", "real.json"]


def test_dev_stdout_and_proc_paths_are_written_in_place_never_renamed_over(tmp_path):
    # Checked without writing: a rename over /dev/stdout (as root) would replace the node itself.
    from model.cli_support import _writes_directly

    assert _writes_directly("/dev/stdout") and _writes_directly("/proc/self/fd/1")
    assert not _writes_directly(tmp_path / "new.json")
    (tmp_path / "old.json").write_text("{}")
    assert not _writes_directly(tmp_path / "old.json")


def test_output_on_a_device_is_written_in_place_not_replaced(files, capsys):
    # A pseudo-terminal's slave is a character device we may write to safely (the master reads it);
    # a rename over it would replace the device node with a regular file.
    master, slave = os.openpty()
    try:
        device = os.ttyname(slave)
        status, _, err = run_cli(identify_main, ["compensate", files / "t.csv", "--result", files / "r.json",
                                                 "--position-only", "-o", device], capsys)
        assert status == 0, err
        assert stat.S_ISCHR(os.stat(device).st_mode)
        assert os.read(master, 4096).startswith(b"q1,q2,error")
    finally:
        os.close(master)
        os.close(slave)


def test_full_stdout_is_one_line_and_no_traceback(files):
    # The audit's `model reduce ... > /dev/full` as a real process (the interpreter's own final flush
    # of stdout must not print a traceback either).
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "model", "reduce", str(files / "s.toml")], stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.splitlines()) == 1 and "standard output" in p.stderr, p.stderr


class _FullStdout(io.RawIOBase):
    """A stdout on a full device: every write fails with ENOSPC."""

    def writable(self):
        return True

    def write(self, b):
        raise OSError(errno.ENOSPC, "No space left on device")


def test_compensate_to_a_full_stdout_is_one_line(files, capsys, monkeypatch):
    # The audit's `compensate ... > /dev/full`, in-process: stdout is a buffered writer on a full device.
    monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(io.BufferedWriter(_FullStdout(), 64)))
    status = identify_main(["compensate", str(files / "t.csv"), "--result", str(files / "r.json"),
                            "--position-only"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.splitlines()) == 1 and "standard output" in err, err


def test_output_file_on_a_full_device_is_one_line(files, capsys):
    status, _, err = run_cli(model_main, ["reduce", files / "s.toml", "-o", "/dev/full"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "/dev/full" in err, err
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_failed_plots_write_leaves_no_directory_no_png_no_report(files, tmp_path, capsys, monkeypatch):
    """`--plots DIR` on a full disk: the second PNG fails; the first is removed again, the directory
    this run created is removed, and result.json is not written."""
    import identify.plots as plots
    import model.cli_support as support

    # The write mechanism is under test, not matplotlib: two small PNG payloads stand in for the figures.
    monkeypatch.setattr(plots, "render_plots", lambda result, m: {name: b"\x89PNG fake" for name in plots.PLOT_FILES})
    monkeypatch.setattr(plots, "require_matplotlib", lambda: None)

    real_replace, calls = os.replace, []

    def replace(a, b):
        calls.append(b)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(a, b)

    monkeypatch.setattr(support.os, "replace", replace)
    status, _, err = run_cli(identify_main, [files / "m.csv", "--robot", "planar2r", "-o", tmp_path / "r.json",
                                             "--plots", tmp_path / "plots"], capsys)
    assert status == 2 and len(err.splitlines()) == 1 and "No space left" in err, err
    assert listing(tmp_path) == []
