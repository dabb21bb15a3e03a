"""``python -m identify ... --html report.html``: the identification report for people.

A view of the ``result.json`` document (:func:`identify.report.result_document`)
and of the :class:`~identify.result.IdentificationResult` it was made from:
every number on the page is read from the document (``data-key`` names its
place); the residual histogram reads the result's residual vectors. Figures:
distance RMS per configuration before and after (outliers marked when the
result has ``outliers``), histogram of the coordinate residuals after
identification, deviations with their 95 % intervals, correlation matrix of
the robot parameters.
"""

import numpy as np

from model.html_report import escape, figure, number, page, pyplot, section, table

__all__ = ["identification_html", "verdict"]


def verdict(document):
    """(level, sentence) of an identification, from its ``result.json`` document."""
    res = document["residuals"]
    before, after = res.get("before"), res["after"]
    outliers = document.get("outliers") or []
    excluded = sum(1 for o in outliers if o.get("excluded"))
    warnings = document.get("warnings") or []
    if not document["converged"]:
        return "bad", (f"NOT converged after {document['iterations']} iterations: the estimates below "
                       "are not a least-squares fit; do not compensate with them.")
    text = f"Converged in {document['iterations']} iterations: distance RMS {after['distance']['rms']:.4g} mm"
    if before is not None:
        text += f" after identification ({before['distance']['rms']:.4g} mm before)"
    text += f", noise sigma {document['sigma']:.4g} mm"
    if outliers:
        text += f"; {len(outliers)} outlier(s), {excluded} excluded"
    level = "ok"
    if warnings or document.get("plausible") is False:
        level = "warn"
        text += f"; {len(warnings)} warning(s), read them below"
    if document.get("plausible") is False:
        text += "; deviations IMPLAUSIBLE (accepted with --accept-implausible)"
    return level, text + "."


def _outlier_configs(document):
    """config id -> 'excluded' or 'kept' (a config with any excluded point counts as excluded)."""
    marks = {}
    for o in document.get("outliers") or []:
        c = str(o["config"])
        marks[c] = "excluded" if o.get("excluded") or marks.get(c) == "excluded" else "kept"
    return marks


def _residual_bars(document):
    plt = pyplot()
    res = document["residuals"]
    keys = [k for k in ("before", "after") if k in res and "per_configuration" in res[k]]
    marks = _outlier_configs(document)
    order = []
    for k in keys:
        for row in res[k]["per_configuration"]:
            if str(row["config"]) not in order:
                order.append(str(row["config"]))
    order += [c for c in marks if c not in order]       # an excluded config may have no residual row
    x = np.arange(len(order))
    fig, axes = plt.subplots(len(keys), 1, figsize=(11, 2.6 * len(keys) + 0.6), sharex=True, squeeze=False)
    for ax, k in zip(axes[:, 0], keys):
        value = {str(r["config"]): r["distance"]["rms"] for r in res[k]["per_configuration"]}
        heights = np.array([value.get(c, np.nan) for c in order])
        colours = ["tab:red" if c in marks else ("0.6" if k == "before" else "tab:blue") for c in order]
        ax.bar(x, np.nan_to_num(heights), width=0.8, color=colours)
        ax.set_ylabel("distance RMS [mm]")
        ax.set_title("before (nominal robot, best-fit stations and tool points)" if k == "before"
                     else "after identification", fontsize=10)
        top = np.nanmax(heights) if np.any(np.isfinite(heights)) else 1.0
        for i, c in enumerate(order):
            if c in marks:
                ax.annotate("x" if marks[c] == "excluded" else "!", (i, top * 1.02), ha="center",
                            color="tab:red", fontsize=11, fontweight="bold", annotation_clip=False)
    if marks:
        from matplotlib.patches import Patch

        axes[0, 0].legend(handles=[Patch(color="tab:red", label="config with an outlier (x excluded, ! kept)")],
                          loc="upper right", fontsize=8)
    ax = axes[-1, 0]
    step = max(1, len(order) // 30)
    ax.set_xticks(x[::step])
    ax.set_xticklabels(order[::step], rotation=90 if len(order) > 12 else 0, fontsize=7)
    ax.set_xlabel("configuration (file order)")
    fig.tight_layout()
    caption = ("Distance RMS of each configuration's reference points, before and after identification"
               + ("; red: configurations with an outlier." if marks else "."))
    return figure(fig, caption, "residuals per configuration")


def _residual_histogram(result, document):
    plt = pyplot()
    e = np.asarray(result.residuals["after"].residuals, dtype=float)
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    bins = max(10, min(60, int(np.sqrt(e.size)) + 1))
    edges = np.histogram_bin_edges(e.ravel(), bins=bins)
    ax.hist(e.ravel(), bins=edges, density=True, color="0.8", edgecolor="0.5", label="x, y and z")
    for k, (axis, colour) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"))):
        ax.hist(e[:, k], bins=edges, density=True, histtype="step", color=colour, lw=1.3, label=axis)
    s = document["sigma"]
    if s > 0:
        grid = np.linspace(min(e.min(), -3 * s), max(e.max(), 3 * s), 200)
        ax.plot(grid, np.exp(-0.5 * (grid / s) ** 2) / (s * np.sqrt(2 * np.pi)), "k-",
                label=f"normal, sigma {s:.4g} mm")
    ax.set_xlabel("coordinate residual after identification [mm]")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return figure(fig, f"Histogram of the {e.shape[0]} x, y, z residuals after identification, with the "
                       "normal density of the estimated noise sigma.", "residual histogram")


def _deviation_figure(document):
    plt = pyplot()
    free = [p for p in document["parameters"] if not p.get("fixed")]
    units = list(dict.fromkeys(p["unit"] for p in free))        # mm, deg, and any other unit (deg/kN·m)
    groups = [(u, [p for p in free if p["unit"] == u]) for u in units]
    fig, axes = plt.subplots(1, len(groups), figsize=(11, 0.28 * max(len(ps) for _, ps in groups) + 1.4),
                             squeeze=False)
    for ax, (unit, ps) in zip(axes[0], groups):
        y = np.arange(len(ps))[::-1]
        dev = np.array([p["deviation"] for p in ps])
        half = np.array([(p["ci95"][1] - p["ci95"][0]) / 2 for p in ps])
        colours = ["tab:red" if p.get("at_bound") else "tab:blue" for p in ps]
        ax.errorbar(dev, y, xerr=half, fmt="none", ecolor="0.4", capsize=3)
        ax.scatter(dev, y, c=colours, s=18, zorder=3)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_yticks(y)
        ax.set_yticklabels([p["name"] for p in ps], fontsize=8)
        ax.set_xlabel(f"deviation from nominal [{unit}]")
        ax.xaxis.set_major_locator(plt.MaxNLocator(5 if len(groups) < 3 else 4))
    fig.tight_layout()
    return figure(fig, "Identified deviations with their 95 % intervals (Student t); red: on a bound "
                       "(its interval is not a confidence interval).", "deviations with 95% intervals")


def _correlation_figure(document):
    from .uncertainty import correlation_matrix

    plt = pyplot()
    cov = document["covariance"]
    parameters = {p["name"] for p in document["parameters"] if not p.get("fixed")}
    idx = [k for k, n in enumerate(cov["names"]) if n in parameters]
    names = [cov["names"][k] for k in idx]
    C = correlation_matrix(np.asarray(cov["matrix"], dtype=float)[np.ix_(idx, idx)])
    size = min(10.0, 2.5 + 0.3 * len(names))
    fig, ax = plt.subplots(figsize=(size + 1.2, size))
    im = ax.imshow(C, cmap="RdBu_r", vmin=-1.0, vmax=1.0, interpolation="nearest")
    ax.set_xticks(range(len(names)))
    ax.set_yticks(range(len(names)))
    ax.set_xticklabels(names, rotation=90, fontsize=7)
    ax.set_yticklabels(names, fontsize=7)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="correlation")
    fig.tight_layout()
    return figure(fig, "Correlation matrix of the identified robot parameters (from the covariance of "
                       "result.json); |r| near 1 means the data hardly tell the two apart.",
                  "parameter correlation matrix")


def _summary(document):
    rows = [["noise sigma [mm]", number(document["sigma"], ".6g", "sigma")],
            ["chi2 / dof", number(document["chi2_dof"], ".6g", "chi2_dof")],
            ["degrees of freedom", number(document["dof"], "d", "dof")],
            ["iterations", number(document["iterations"], "d", "iterations")],
            ["converged", "yes" if document["converged"] else "NO"],
            ["method", document["method"]],
            ["condition (column-scaled Jacobian)", number(document.get("condition"), ".4g", "condition")]]
    m = document.get("measurements")
    if m:
        rows[:0] = [["measurement file", m["file"]],
                    ["rows (points measured)", number(m["rows"], "d", "measurements.rows")],
                    ["configurations", number(m["configs"], "d", "measurements.configs")],
                    ["stations", ", ".join(m["stations"])]]
    if "plausible" in document:
        rows.append(["plausible", "yes" if document["plausible"] else "NO"])
    return table(["", "value"], rows)


def _residual_table(document):
    res = document["residuals"]
    keys = [k for k in ("before", "after", "validation", "cv") if k in res]
    rows = []
    for kind in ("coordinate", "distance"):
        for stat in ("max", "rms"):
            row = [f"{kind}-based {stat.upper() if stat == 'rms' else stat}"]
            for k in keys:
                value = res[k].get(kind, {}).get(stat)
                row.append(number(value, ".6g", f"residuals.{k}.{kind}.{stat}"))
            rows.append(row)
    names = {"validation": "held-out (--validate)",
             "cv": f"{res['cv'].get('folds', 'K')}-fold cross-validation" if "cv" in res else "cv"}
    return table(["residuals [mm]"] + [names.get(k, k) for k in keys], rows)


def _parameter_table(document):
    rows, flagged = [], []
    sampling = any("ci95_sampling" in p for p in document["parameters"])
    for i, p in enumerate(document["parameters"]):
        key = f"parameters.{i}"
        note = "fixed at nominal" if p.get("fixed") else ("on a bound" if p.get("at_bound") else "")
        if p.get("at_bound"):
            flagged.append(i)
        row = [p["name"], p["unit"], number(p["nominal"], ".6g", f"{key}.nominal"),
               number(p["deviation"], "+.6g", f"{key}.deviation"),
               number(p["std"], ".4g", f"{key}.std"),
               number(p["ci95"][0], ".6g", f"{key}.ci95.0"), number(p["ci95"][1], ".6g", f"{key}.ci95.1")]
        if sampling:
            lo, hi = p.get("ci95_sampling", (None, None))
            row += [number(lo, ".6g", f"{key}.ci95_sampling.0"), number(hi, ".6g", f"{key}.ci95_sampling.1")]
        rows.append(row + [note])
    header = ["parameter", "unit", "nominal", "deviation", "std", "estimate 95 % lo", "95 % hi"]
    if sampling:
        header += ["sampling 95 % lo", "sampling 95 % hi"]
    return table(header + ["note"], rows, flagged)


def _tool_table(document):
    rows = []
    for i, t in enumerate(document["tool_points"]):
        key = f"tool_points.{i}"
        rows.append([f"P{t['point']}"] + [number(v, ".6g", f"{key}.estimate.{a}") for a, v in enumerate(t["estimate"])]
                    + [number(v, ".4g", f"{key}.std.{a}") for a, v in enumerate(t["std"])]
                    + ["known" if t.get("known") else "estimated"])
    return table(["point", "x [mm]", "y [mm]", "z [mm]", "std x", "std y", "std z", "status"], rows)


def _station_table(document):
    rows = []
    for i, s in enumerate(document["stations"]):
        key = f"stations.{i}"
        rows.append([s["id"]] + [number(v, ".6g", f"{key}.translation.{a}") for a, v in enumerate(s["translation"])]
                    + [number(v, ".6g", f"{key}.rotation.{a}") for a, v in enumerate(s["rotation"])]
                    + [number(v, ".3g", f"{key}.std.{a}") for a, v in enumerate(s["std"])]
                    + ["known (the base frame)" if s.get("known") else "estimated"])
    return table(["station", "tx [mm]", "ty [mm]", "tz [mm]", "rx [deg]", "ry [deg]", "rz [deg]",
                  "std tx", "std ty", "std tz", "std rx", "std ry", "std rz", "status"], rows)


def _outlier_table(document):
    rows = []
    for i, o in enumerate(document["outliers"]):
        key = f"outliers.{i}"
        rows.append([str(o["config"]), str(o.get("point", "")), str(o.get("station", "")),
                     number(o.get("residual_mm"), ".6g", f"{key}.residual_mm"),
                     number(o.get("statistic"), ".4g", f"{key}.statistic"),
                     number(o.get("threshold"), ".4g", f"{key}.threshold"),
                     ("excluded" if o.get("excluded") else "kept")
                     + {"config": " (whole config)", "user": " (--exclude)"}.get(o.get("level"), "")])
    return table(["config", "point", "station", "residual [mm]", "statistic", "threshold", "status"], rows,
                 [i for i, o in enumerate(document["outliers"]) if o.get("excluded")])


def identification_html(document, result, provenance):
    """The HTML report of an identification.

    Parameters
    ----------
    document : dict
        The ``result.json`` document written by the same run.
    result : IdentificationResult
        The result the document was made from (residual vectors for the histogram).
    provenance : dict
        :func:`model.provenance.provenance`.

    Returns
    -------
    str
    """
    robot = document["robot"].get("name", "robot")
    m = document.get("measurements") or {}
    sections = [section("Summary", _summary(document)),
                section("Residuals", _residual_table(document), _residual_bars(document),
                        _residual_histogram(result, document))]
    if "outliers" in document:
        body = (_outlier_table(document) if document["outliers"]
                else "<p>No outliers found.</p>")
        sections.append(section("Outliers", body))
    sections.append(section("Robot parameters", _parameter_table(document), _deviation_figure(document),
                            _correlation_figure(document)))
    sections.append(section("Tool points (flange frame F)", _tool_table(document)))
    sections.append(section("Tracker stations (y = t + R p)", _station_table(document)))
    if document.get("warnings"):
        items = "".join(f"<li>{escape(w)}</li>" for w in document["warnings"])
        sections.append(section("Warnings", f'<ul class="warnings">{items}</ul>'))
    subtitle = (f"robot {robot}; measurements {m.get('file', '?')}; {document['method']} method; "
                f"{provenance['date']}")
    return page(f"Identification report: {robot}", subtitle, verdict(document), sections, provenance)
