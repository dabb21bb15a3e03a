"""Mutation testing of the core modules with mutmut: which small bugs does the suite miss?

Not part of CI (slow: every mutant reruns the tests that reach it). Run it after changing
model/, doe/criteria.py, doe/rounding.py or identify/uncertainty.py, and read the survivors:
each is either a missing test or an equivalent mutant (say which in the commit).

    python -m pip install mutmut
    python benchmarks/mutation.py                       # every target below
    python benchmarks/mutation.py doe/rounding.py       # one module
    python benchmarks/mutation.py doe/criteria.py --only 'doe.criteria.x_make_criterion*'
    python benchmarks/mutation.py --list                # the targets and their tests

The project is copied (tracked files only) to a scratch folder whose ``pyproject.toml``
gains a ``[tool.mutmut]`` table naming the module and its tests, so the working tree is
never touched.  Many survivors are equivalent mutants (a dtype argument, an error message, a
start value that the next loop corrects); read them before writing a test.
Prints, per module: mutants, killed, survived (with their diffs), timeouts, time.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Module -> the tests that are meant to guard it (mutmut still runs only those that reach a mutant).
TARGETS = {
    "doe/rounding.py": ["tests/test_doe_rounding.py"],
    "doe/criteria.py": ["tests/test_doe_relaxation.py", "tests/test_doe_rounding.py",
                        "tests/test_doe_design_planar.py", "tests/test_doe_refinement.py"],
    "identify/uncertainty.py": ["tests/test_identify_uncertainty.py", "tests/test_identify_honesty.py",
                                "tests/test_identify_solver.py"],
    "model/kinematics.py": ["tests/test_model_kinematics.py", "tests/test_model_jacobians.py"],
    "model/rotations.py": ["tests/test_model_rotations_and_rigid_fit.py", "tests/test_model_jacobians.py"],
    "model/tool.py": ["tests/test_model_rotations_and_rigid_fit.py", "tests/test_model_jacobians.py"],
    "model/unknowns.py": ["tests/test_model_jacobians.py", "tests/test_doe_design_kr270.py"],
}


def _copy_project(dest):
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in files.splitlines():
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def run_module(module, tests, timeout_s, only=()):
    """Run mutmut on ``module`` with ``tests`` (``only``: mutant name globs, e.g.
    ``doe.criteria.x_make_criterion*``); returns a dict of counts and the survivors' diffs."""
    with tempfile.TemporaryDirectory(prefix="robocal-mutmut-") as tmp:
        work = Path(tmp)
        _copy_project(work)
        with (work / "pyproject.toml").open("a") as f:        # the scratch copy's, not ours
            f.write("\n[tool.mutmut]\n"
                    f"source_paths = [{Path(module).parts[0]!r}]\n"
                    f"only_mutate = [{module!r}]\n"
                    f"pytest_add_cli_args_test_selection = {tests!r}\n"
                    "pytest_add_cli_args = ['-p', 'no:cacheprovider']\n")
        # mutmut puts mutants/ first on sys.path and removes the copy's root; no PYTHONPATH.
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        start = time.perf_counter()
        try:
            subprocess.run([sys.executable, "-m", "mutmut", "run", *only], cwd=work, env=env, capture_output=True,
                           text=True, timeout=timeout_s)
            finished = True
        except subprocess.TimeoutExpired:
            finished = False
        elapsed = time.perf_counter() - start
        results = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work,
                                 env=env, capture_output=True, text=True).stdout
        counts, survivors = {}, []
        for line in results.splitlines():
            name, _, status = line.strip().rpartition(": ")
            if not name:
                continue
            counts[status] = counts.get(status, 0) + 1
            if status == "survived":
                diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=env,
                                      capture_output=True, text=True).stdout
                survivors.append((name, diff))
        return {"module": module, "finished": finished, "time_s": elapsed, "counts": counts,
                "survivors": survivors}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("modules", nargs="*", help="modules to mutate (default: every target)")
    p.add_argument("--list", action="store_true", help="print the targets and their tests")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per module (default 3600)")
    p.add_argument("--only", action="append", default=[], metavar="GLOB",
                   help="mutant names to run, e.g. 'doe.criteria.x_make_criterion*' (repeatable)")
    args = p.parse_args(argv)
    if args.list:
        for module, tests in TARGETS.items():
            print(f"{module}: {' '.join(tests)}")
        return 0
    try:
        import mutmut  # noqa: F401
    except ImportError:
        print("mutmut is not installed: python -m pip install mutmut", file=sys.stderr)
        return 2
    unknown = [m for m in args.modules if m not in TARGETS]
    if unknown:
        print(f"unknown target(s) {', '.join(unknown)}; --list shows them", file=sys.stderr)
        return 2
    for module in args.modules or TARGETS:
        r = run_module(module, TARGETS[module], args.timeout, tuple(args.only))
        c = r["counts"]
        total = sum(c.values())
        print(f"{module}: {total} mutants, killed {c.get('killed', 0)}, survived {c.get('survived', 0)}, "
              f"timeout {c.get('timeout', 0)}, other {total - sum(c.get(k, 0) for k in ('killed', 'survived', 'timeout'))}"
              f", {r['time_s']:.0f} s{'' if r['finished'] else ' (stopped at the timeout)'}", flush=True)
        for name, diff in r["survivors"]:
            print(f"  survived {name}\n" + "\n".join("    " + line for line in diff.splitlines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
