"""``python -m doe design ... --html design.html``: the design report for people.

A view of the ``design.json`` document (:func:`doe.result.design_document`,
with ``tradeoff`` and ``target`` when asked) and of the
:class:`~doe.result.DesignResult` it was made from: the numbers are read from
the document (``data-key`` names their place), the plan table from the plan
written to ``plan.csv``. Figures: the plan as the robot in 3-D at each pose
(:func:`doe.plan_figure.plan_figure`), and rho0 against the number of
distinct poses m.

rho0 against m: with ``--tradeoff`` the figure draws the trade-off the
command computed (one designed plan per m). Without it, it draws the plans
the design already made, each at its own m: the plan written, the D-optimal
comparison plan, the median of the random plans (N poses drawn), and the
relaxed bound (m free) as a line; the caption says that ``--tradeoff`` gives
the curve. The report designs nothing itself.
"""

import numpy as np

from model.html_report import escape, figure, number, other_values, page, pyplot, section, table

from .plan_figure import plan_figure

__all__ = ["design_html", "verdict", "plan_table"]


def verdict(document, result):
    """(level, sentence) of a design, from its ``design.json`` document and its messages."""
    rho0, bound = document["rho0"], document["bound"]
    text = (f"Plan of {document['measurements']} measurements on {document['poses']} poses: "
            f"rho0 {rho0:.4g} mm at the test pose, {round(100 * (rho0 / bound - 1), 1) + 0.0:+.1f} % against the relaxed "
            f"bound {bound:.4g} mm (certified efficiency {document['efficiency']:.4f}); random plans "
            f"{document['random_rho0'] / rho0:.2f} times worse, the D-optimal plan "
            f"{document['d_optimal_rho0'] / rho0:.2f} times")
    target = document.get("target")
    if target:
        text += (f"; target rho0 {target['rho0']:.4g} mm reached with N = {target['measurements']} "
                 f"(rho0 {target['achieved_rho0']:.4g} mm)")
    level = "warn" if result.messages else "ok"
    if result.messages:
        text += f"; {len(result.messages)} solver note(s) below"
    return level, text + "."


def plan_table(plan, robot):
    """The plan's poses as ``plan.csv`` holds them: pose, q1..qN [deg or mm], repeats, and with
    tracker placements the station and the visible points of each pose."""
    units = ["mm" if t == "prismatic" else "deg" for t in robot.joint_types]
    header = ["pose"] + [f"q{k + 1} [{u}]" for k, u in enumerate(units)] + ["repeats"]
    ids = plan.pose_ids or tuple(str(i + 1) for i in range(plan.poses))
    rows = [[str(p)] + [number(round(float(v), 4) + 0.0, ".4f") for v in q] + [number(int(r), "d")]
            for p, q, r in zip(ids, plan.q, plan.repeats)]
    stations = tuple(getattr(plan, "stations", ()) or ())
    if stations:
        header.append("station")
        for row, s in zip(rows, stations):
            row.append(str(s))
    points = getattr(plan, "points", None)
    if points is not None:
        header.append("points")
        for row, visible in zip(rows, np.asarray(points, dtype=bool)):
            row.append(";".join(str(j + 1) for j in np.flatnonzero(visible)))
    return table(header, rows)


def _keep_out(robot):
    boxes = getattr(robot, "keep_out", None) or ()
    out = []
    for b in boxes:
        if isinstance(b, dict):
            out.append((b["min"], b["max"]))
        elif hasattr(b, "min") and hasattr(b, "max"):
            out.append((b.min, b.max))
        else:
            out.append(tuple(b))
    return out


def trackers_of(plan):
    """Tracker placements of a plan: dict station id -> position [mm, base frame], or None."""
    t = getattr(plan, "trackers", None)
    if not t:
        return None
    if not isinstance(t, dict):
        t = {f"S{k + 1}": p for k, p in enumerate(np.asarray(t, dtype=float).reshape(-1, 3))}
    return {str(k): np.asarray(v, dtype=float) for k, v in t.items()}


def plan_section(robot, plan, test_poses):
    """Section: the plan table and the plan drawn in 3-D."""
    fig = plan_figure(robot, plan.q, test_poses=test_poses, trackers=trackers_of(plan),
                      stations=tuple(getattr(plan, "stations", ()) or ()), keep_out=_keep_out(robot))
    caption = (f"The {plan.poses} poses of the plan drawn with the robot's nominal kinematics (base frame, "
               "mm): base, joint origins, flange and TCP; the test pose dashed red; grey box: the "
               "work cell" + ("; red boxes: keep-out zones" if _keep_out(robot) else "")
               + ("; triangles: tracker placements, dotted: each pose's line to its tracker"
                  if trackers_of(plan) is not None else "") + ".")
    return section("Plan", plan_table(plan, robot), figure(fig, caption, "plan poses in 3-D"))


def _tradeoff_figure(document, result):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    rows = document.get("tradeoff")
    values = [document["rho0"], document["bound"], document["random_rho0"], document["d_optimal_rho0"]]
    if rows:
        m = [r["poses"] for r in rows]
        ax.plot(m, [r["rho0"] for r in rows], "o-", color="tab:blue", label="designed plan with m poses")
        values += [r["rho0"] for r in rows]
    ax.axhline(document["bound"], color="0.4", ls="--", lw=1, label="relaxed bound (m free)")
    ax.plot([document["poses"]], [document["rho0"]], "*", ms=14, color="tab:green", label="plan written")
    if result.d_optimal_plan is not None:
        ax.plot([result.d_optimal_plan.poses], [document["d_optimal_rho0"]], "s", color="tab:purple",
                label="D-optimal plan")
    ax.plot([document["measurements"]], [document["random_rho0"]], "v", color="tab:red",
            label="random plans (median of 100)")
    finite = [v for v in values if v is not None and np.isfinite(v) and v > 0]
    if finite and max(finite) / min(finite) > 5:
        ax.set_yscale("log")
    ax.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    lo, hi = ax.get_xlim()
    if hi - lo < 4:
        ax.set_xlim((lo + hi) / 2 - 2, (lo + hi) / 2 + 2)
    ax.set_xlabel("number of distinct poses m")
    ax.set_ylabel("rho0 [mm]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    caption = (f"rho0 at the test pose against the number of distinct poses m, N = {document['measurements']} "
               "measurements. " + ("The curve is the trade-off of --tradeoff." if rows else
                                   "Run with --tradeoff to add the curve of one designed plan per m; "
                                   "shown here are the plans the design made."))
    return figure(fig, caption, "rho0 against the number of poses")


def _feasibility_table(f):
    """The margins, keep-out boxes and tracker placements every pose meets (``feasibility``)."""
    labels = {"joint_margin": "joint margin [deg, mm for prismatic]", "workcell_margin_mm": "work-cell margin [mm]",
              "keep_out": "keep-out boxes", "link_radius_mm": "link capsule radius [mm]",
              "acceptance_deg": "reflector acceptance [deg]"}
    rows = [[labels.get(k, k), number(v, "d" if isinstance(v, int) else ".6g", f"feasibility.{k}")]
            for k, v in f.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    for i, t in enumerate(f.get("trackers") or []):
        rows.append([f"tracker {t['station']} [mm, base frame]",
                     ", ".join(format(v, ".6g") for v in t["position_mm"])])
    return table(["", "value"], rows)


_SUMMARY = [("rho0 of the plan [mm]", "rho0", ".6g"), ("relaxed bound [mm]", "bound", ".6g"),
            ("certified efficiency", "efficiency", ".6f"), ("measurements N", "measurements", "d"),
            ("distinct poses m", "poses", "d"), ("noise sigma [mm]", "sigma", ".6g"),
            ("candidates K", "candidates", "d"), ("random plans, median rho0 [mm]", "random_rho0", ".6g"),
            ("D-optimal plan rho0 [mm]", "d_optimal_rho0", ".6g"), ("time [s]", "time_s", ".3g")]


def design_html(document, result, provenance, terminal_lines):
    """The HTML report of a design.

    Parameters
    ----------
    document : dict
        The ``design.json`` document written by the same run.
    result : DesignResult
    provenance : dict
        :func:`model.provenance.provenance`.
    terminal_lines : list of str
        What the command printed (shown verbatim).

    Returns
    -------
    str
    """
    space = result.context
    robot = space.robot
    rows = [["criterion", document["criterion"]]]
    rows += [[label, number(document.get(key), fmt, key)] for label, key, fmt in _SUMMARY]
    target = document.get("target")
    if target:
        rows += [["target rho0 [mm]", number(target["rho0"], ".6g", "target.rho0")],
                 ["N reaching the target", number(target["measurements"], "d", "target.measurements")],
                 ["its rho0 [mm]", number(target["achieved_rho0"], ".6g", "target.achieved_rho0")]]
    rows += other_values(document, {key for _, key, _ in _SUMMARY} | {"criterion", "target", "tradeoff",
                                                                      "feasibility"})
    sections = [section("Summary", table(["", "value"], rows))]
    if document.get("feasibility"):
        sections.append(section("Feasibility", _feasibility_table(document["feasibility"])))
    sections.append(plan_section(robot, result.plan, result.test_poses))
    parts = []
    if document.get("tradeoff"):
        parts.append(table(["poses m", "repeats", "rho0 [mm]"],
                           [[number(r["poses"], "d", f"tradeoff.{i}.poses"), ",".join(map(str, r["repeats"])),
                             number(r["rho0"], ".6g", f"tradeoff.{i}.rho0")]
                            for i, r in enumerate(document["tradeoff"])]))
    parts.append(_tradeoff_figure(document, result))
    sections.append(section("rho0 against the number of poses", *parts))
    if result.messages:
        items = "".join(f"<li>{escape(m)}</li>" for m in result.messages)
        sections.append(section("Solver notes", f'<ul class="warnings">{items}</ul>'))
    sections.append(section("Command output", f"<pre>{escape(chr(10).join(terminal_lines))}</pre>"))
    subtitle = (f"robot {robot.name}; criterion {document['criterion']}; N = {document['measurements']}; "
                f"{provenance['date']}")
    return page(f"Design report: {robot.name}", subtitle, verdict(document, result), sections, provenance)
