"""``python -m doe design``: choose the measurement poses (SPEC, Commands; ``design.json``)."""

import json
import sys
from pathlib import Path

import numpy as np

from model.cli_support import check_outputs, parse_names, parse_test_poses, robot_input, write_files_atomic
from model.errors import UserError

__all__ = ["run", "summary_lines"]


def _fmt_q(q):
    return ",".join(f"{v:g}" for v in np.round(q, 4))


def _feasibility_phrase(f):
    """What every candidate and plan pose meets, in words."""
    text = (f"poses within the joint limits less {f.joint_margin:g} deg (mm for prismatic joints)"
            + (f", every reference point in the work-cell box less {f.workcell_margin:g} mm"
               if f.workcell is not None else " (no work-cell box)"))
    if f.keep_out:
        text += f", clear of {len(f.keep_out)} keep-out box(es) (links as {f.link_radius:g} mm capsules)"
    if f.has_trackers:
        text = (f"(pose, station) pairs from {f.trackers.shape[0]} tracker placement(s), " + text
                + f", each showing a tracker at least one point within {f.robot.acceptance_deg:g} deg")
    return text


def summary_lines(result):
    """Human summary of a :class:`~doe.result.DesignResult` (the stdout of the command)."""
    space = result.context
    u = space.unknowns
    groups = [f"{u.n_parameters} robot parameters"]
    if u.station_ids:
        groups.append(f"station {','.join(u.station_ids)}")
    if u.point_indices:
        groups.append(f"{len(u.point_indices)} tool points")
    rd = result.relaxation
    tp = "; ".join(_fmt_q(q) for q in result.test_poses)
    lines = [
        f"robot {space.robot.name}: {len(result.unknowns)} unknowns ({', '.join(groups)}); "
        f"test pose(s) {tp} deg; sigma {result.sigma:g} mm",
        f"candidates: {result.candidates} " + _feasibility_phrase(space.feasibility),
        f"relaxed design ({result.criterion}): certified efficiency {result.efficiency:.6f} "
        f"({rd.status}, {rd.solver}, {rd.rounds} conic round(s), support {rd.support.size}, "
        f"{rd.time_s:.2f} s)",
        f"bound: rho0 {result.bound:.6g} mm for N = {result.measurements} (relaxed test-pose design over "
        f"the candidates, efficiency {result.bound_efficiency:.6f}; refined poses may go below it)",
    ]
    lines += plan_lines(result)
    for m in result.messages:
        lines.append(f"note: {m}")
    return lines


def plan_lines(result):
    """The lines that describe the plan written: its N and poses, rho0, the comparison plans, criteria."""
    k = result.plan.repeats
    rep = f"repeats {','.join(str(int(r)) for r in k)}"
    rel = 100.0 * (result.rho0 / result.bound - 1.0)
    if not result.refined:
        refine = "refinement found no feasible improvement"
    elif result.rho0 <= result.unrefined_rho0 or result.criterion == "test-pose":
        refine = f"refined in joint space from {result.unrefined_rho0:.6g} mm"
    else:   # refinement improved the design's own criterion (D, A, E), not rho0
        refine = (f"refined in joint space for the {result.criterion} criterion; rho0 was "
                  f"{result.unrefined_rho0:.6g} mm before")
    lines = [
        f"plan: {result.measurements} measurements on {result.poses} distinct poses ({rep})",
        f"rho0 = {result.rho0:.6g} mm ({rel:+.2f}% against the bound; {refine})",
        f"comparison: random plans {result.random_rho0:.6g} mm (median of 100), "
        f"D-optimal plan {result.d_optimal_rho0:.6g} mm",
        "plan criteria (pi block of M^-1, SPEC units, sigma = 1): D = log det {D:.6g}, A = trace {A:.6g}, "
        "E = largest eigenvalue {E:.6g}; condition number of the column-scaled M {condition:.4g}"
        .format(**result.plan_criteria),
    ]
    return lines


def tradeoff_lines(rows, N):
    lines = [f"trade-off for N = {N} (rho0 against the number of distinct poses m):",
             f"{'m':>5}  {'k x m':>12}  {'repeats':<24} {'rho0 [mm]':>12}"]
    for row in rows:
        m = row["poses"]
        reps = row["repeats"]
        k = N / m
        km = f"{N // m} x {m}" if N % m == 0 else f"{k:.2f} x {m}"
        lines.append(f"{m:>5}  {km:>12}  {','.join(map(str, reps)):<24} {row['rho0']:>12.6g}")
    return lines


def _process_started():
    """perf_counter() value when this process started, when it runs ``python -m doe`` (Linux
    /proc); else now (called in another program's process)."""
    import os
    import time

    now = time.perf_counter()
    main = os.path.abspath(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    if os.path.basename(main) != "__main__.py" or os.path.basename(os.path.dirname(main)) != "doe":
        return now
    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        elapsed = uptime - start_ticks / os.sysconf("SC_CLK_TCK")
        return now - elapsed if 0.0 <= elapsed < 3600.0 else now
    except (OSError, ValueError, IndexError):
        return now


def run(args):
    import time

    started = _process_started()               # the time printed is the whole command's
    from model import load_robot
    from model.units import units_from_args
    from model.unknowns import parse_known

    from .candidates import read_candidates
    from .feasibility import Feasibility, parse_tracker
    from .optimal_design import design, design_at, smallest_measurements, tradeoff
    from .plan import plan_to_csv
    from .result import design_document

    check_outputs([("-o", args.output), ("--report", args.report), ("--html", args.html)],
                  [("candidates file", args.candidates_file), robot_input(args.robot)])
    robot = load_robot(args.robot)
    units = units_from_args(args)
    test_poses = None
    if args.test_pose:
        test_poses = parse_test_poses(args.test_pose, robot, units)
    known = None if args.known is None else parse_known(args.known)
    fix = parse_names(args.fix)
    for name in fix:
        robot.parameter_index(name)
    candidates_source = None
    if args.candidates_file:
        candidates = read_candidates(args.candidates_file, robot, units)
        candidates_source = str(args.candidates_file)
    else:
        if args.candidates < 1:
            raise UserError(f"--candidates {args.candidates}: expected a positive number of poses")
        candidates = int(args.candidates)
    from model.ranges import MAX_SIGMA_MM, check_number

    check_number(args.sigma, MAX_SIGMA_MM, f"--sigma {args.sigma}", "mm", positive=True)
    if args.target_rho0 is not None:
        check_number(args.target_rho0, MAX_SIGMA_MM, f"--target-rho0 {args.target_rho0}", "mm", positive=True)
    out_plan, out_report = Path(args.output), Path(args.report)
    out_html = Path(args.html) if args.html else None

    from model.progress import Progress

    feasibility = Feasibility.build(robot, joint_margin=args.joint_margin, workcell_margin=args.workcell_margin,
                                    trackers=[parse_tracker(t) for t in (args.tracker or [])])
    with Progress(label="doe design") as progress:
        result = design(robot, test_poses=test_poses, measurements=args.measurements, poses=args.poses,
                        sigma=args.sigma, candidates=candidates, seed=args.seed, known=known, fix=fix,
                        criterion=args.criterion, candidates_source=candidates_source, progress=progress,
                        feasibility=feasibility)
    doc = design_document(result)
    printed = summary_lines(result)
    for line in printed:
        print(line)
    if args.tradeoff:
        with Progress(label="doe design") as progress:
            rows = tradeoff(result, progress=progress)
        for line in tradeoff_lines(rows, result.measurements):
            print(line)
            printed.append(line)
        doc["tradeoff"] = [{"poses": r["poses"], "repeats": r["repeats"], "rho0": r["rho0"]} for r in rows]
    if args.target_rho0 is not None:
        with Progress(label="doe design") as progress:
            target = smallest_measurements(result, args.target_rho0, poses=args.poses, progress=progress)
            # The plan written (and design.json) is the one of the N reported.
            tradeoff_doc = doc.get("tradeoff")
            result = design_at(result, target, poses=args.poses, progress=progress)
        doc = design_document(result)
        if tradeoff_doc is not None:
            doc["tradeoff_measurements"] = int(args.measurements)
            doc["tradeoff"] = tradeoff_doc
        line = (f"target rho0 {args.target_rho0:g} mm: reached with N = {target['measurements']} "
                f"measurements on {target['poses']} poses (rho0 = {target['rho0']:.6g} mm, bound "
                f"{result.bound:.6g} mm); this plan is the one written")
        print(line)
        printed.append(line)
        for line in plan_lines(result):          # the written plan's comparisons, as in design.json
            print(line)
            printed.append(line)
        doc["target"] = {"rho0": target["target"], "measurements": target["measurements"],
                         "poses": target["poses"], "achieved_rho0": target["rho0"]}
    doc["time_s"] = time.perf_counter() - started               # the whole command's
    plan_text = plan_to_csv(result.plan)
    report_text = json.dumps(doc, indent=2) + "\n"
    files = [(out_plan, plan_text), (out_report, report_text)]
    if out_html is not None:
        from model.provenance import provenance, robot_source

        from .design_html import design_html

        inputs = [robot_source(args.robot)] + ([("candidates", candidates_source)] if candidates_source else [])
        files.append((out_html, design_html(json.loads(report_text), result,
                                            provenance("python -m doe", getattr(args, "argv", []), inputs),
                                            printed)))
    # Whole or not at all: a failed report leaves the previous plan as it was.
    write_files_atomic(files)
    print(f"wrote {out_plan} and {out_report}" + (f" and {out_html}" if out_html is not None else "")
          + f" ({time.perf_counter() - started:.1f} s)")
    return 0
