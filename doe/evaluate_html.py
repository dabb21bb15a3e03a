"""``python -m doe evaluate PLAN.csv ... --html evaluate.html``: the evaluation report for people.

A view of the ``evaluate.json`` document
(:func:`doe.evaluate_command.evaluation_document`) and of the
:class:`~doe.evaluate.EvaluationResult` it was made from. Figures: the plan
as the robot in 3-D at each pose, and, with trials, the histogram of the
compensated TCP error of every Monte-Carlo trial with the predicted rho0 and
the Monte-Carlo RMS.
"""

import numpy as np

from model.html_report import figure, number, other_values, page, pyplot, section, table

from .design_html import plan_section

__all__ = ["evaluation_html", "verdict"]


def verdict(document, warnings):
    """(level, sentence) of an evaluation: its document and :func:`monte_carlo_warnings`."""
    text = f"Predicted rho0 {document['rho0']:.4g} mm at the test pose"
    if not document.get("trials"):
        return "ok", text + " (no Monte Carlo: run with --trials T to check the prediction)."
    lo, hi = document["mc_ci95"]
    text += (f"; Monte Carlo {document['mc_rho0']:.4g} mm (95 % interval {lo:.4g} to {hi:.4g} mm, "
             f"{document['trials']} trials)")
    if warnings:
        return "warn", text + ": " + "; ".join(warnings) + "."
    return "ok", text + ": the Monte Carlo confirms the prediction."


def _histogram(document, result):
    plt = pyplot()
    e = np.asarray(result.errors, dtype=float).ravel()
    e = e[np.isfinite(e)]
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ax.hist(e, bins=max(10, min(60, int(np.sqrt(e.size)) + 1)), color="0.7", edgecolor="0.4",
            label="compensated TCP error per trial")
    ax.axvline(document["rho0"], color="tab:red", lw=2, label=f"predicted rho0 {document['rho0']:.4g} mm")
    ax.axvline(document["mc_rho0"], color="tab:blue", ls="--", lw=2,
               label=f"Monte-Carlo RMS {document['mc_rho0']:.4g} mm")
    lo, hi = document["mc_ci95"]
    if lo is not None and hi is not None:
        ax.axvspan(lo, hi, color="tab:blue", alpha=0.12, label="its 95 % interval")
    ax.set_xlabel("TCP error after compensation at the test pose(s) [mm]")
    ax.set_ylabel("trials")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return figure(fig, f"Monte Carlo: the TCP error after compensation in each of the {e.size} successful "
                       "trial(s) and test pose(s). rho0 is a root mean square, so it lies right of the "
                       "median of this (chi-like) distribution.", "Monte-Carlo TCP error histogram")


def evaluation_html(document, result, *, robot, plan, test_poses, provenance, warnings=()):
    """The HTML report of an evaluation.

    Parameters
    ----------
    document : dict
        The ``evaluate.json`` document of the same run.
    result : EvaluationResult
    robot : Robot
    plan : Plan
    test_poses : array, shape (n_test_poses, n_joints), [deg or mm]
    provenance : dict
    warnings : sequence of str
        :func:`doe.evaluate_command.monte_carlo_warnings` of the result.

    Returns
    -------
    str
    """
    rows = [["plan", document["plan"]],
            ["measurements N", number(document["measurements"], "d", "measurements")],
            ["distinct poses m", number(document["poses"], "d", "poses")],
            ["noise sigma [mm]", number(document["sigma"], ".6g", "sigma")],
            ["rho0 predicted [mm]", number(document["rho0"], ".6g", "rho0")]]
    if document.get("trials"):
        rows += [["rho0 Monte Carlo [mm]", number(document["mc_rho0"], ".6g", "mc_rho0")],
                 ["95 % interval, low [mm]", number(document["mc_ci95"][0], ".6g", "mc_ci95.0")],
                 ["95 % interval, high [mm]", number(document["mc_ci95"][1], ".6g", "mc_ci95.1")],
                 ["trials", number(document["trials"], "d", "trials")],
                 ["failed trials (left out)", number(document["failures"], "d", "failures")],
                 ["uncompensated TCP error, RMS [mm]",
                  number(document["uncompensated_rms"], ".6g", "uncompensated_rms")],
                 ["compensation", document["compensation"]],
                 ["seed", number(document["seed"], "d", "seed")],
                 ["time [s]", number(document["time_s"], ".3g", "time_s")]]
    else:
        rows.append(["trials", number(0, "d", "trials")])
    rows += other_values(document, {"plan", "measurements", "poses", "sigma", "rho0", "mc_rho0", "mc_ci95",
                                    "trials", "failures", "uncompensated_rms", "compensation", "seed",
                                    "time_s", "test_poses", "mc_rho0_per_test_pose"})
    tp = [[str(i + 1)] + [number(v, ".4f", f"test_poses.{i}.{k}") for k, v in enumerate(q)]
          + ([number(document["mc_rho0_per_test_pose"][i], ".6g", f"mc_rho0_per_test_pose.{i}")]
             if document.get("trials") else [])
          for i, q in enumerate(document["test_poses"])]
    header = ["test pose"] + [f"q{k + 1}" for k in range(len(document["test_poses"][0]))]
    if document.get("trials"):
        header.append("Monte-Carlo rho0 [mm]")
    sections = [section("Summary", table(["", "value"], rows), table(header, tp))]
    if document.get("trials"):
        sections.append(section("Monte Carlo", _histogram(document, result)))
    sections.append(plan_section(robot, plan, test_poses))
    subtitle = f"robot {robot.name}; plan {document['plan']}; {provenance['date']}"
    return page(f"Evaluation report: {robot.name}", subtitle, verdict(document, list(warnings)), sections,
                provenance)
