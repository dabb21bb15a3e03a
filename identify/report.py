"""SPEC's ``result.json`` and the stdout tables (paper Tables 7, 8 and 9).

``result.json`` (``schema_version = 1``): ``robot`` (the NOMINAL robot
document; the identified robot is it with ``deviation`` and ``tool_points``),
``parameters`` in model order, ``stations``, ``tool_points``, ``tcp``,
``sigma``, ``chi2_dof``, ``dof``, ``residuals`` (``before``, ``after``,
``validation``), ``iterations``, ``converged``, ``covariance`` (names in x
order, mm and deg, a-posteriori, zero rows/columns on a bound). ``ci95``
brackets the ``estimate`` (Student t on ``dof``); a station's ``std`` is that
of ``[tx, ty, tz]`` [mm] and of its small rotation in the tracker frame
``[rx, ry, rz]`` [deg].
"""

import numpy as np

from model.kinematics import DEG
from model.robot_file import robot_to_dict
from model.rotations import vector_from_rotation

__all__ = ["result_document", "read_result_document", "format_tables", "format_outliers"]


def read_result_document(path):
    """The parsed result.json (or truth.json) at ``path``, for compensation and export."""
    import json

    from model.csv_rows import read_data_text
    from model.errors import DataFileError

    text = read_data_text(path, "result file; run python -m identify first")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise DataFileError(path, f"not a readable JSON result ({e})") from None


def _floats(a):
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def result_document(result, robot=None, *, validation=None, source=None, extra=None, details=True):
    """The ``result.json`` document of an identification.

    Parameters
    ----------
    result : IdentificationResult
    robot : Robot, optional
        The nominal robot (default ``result.robot``).
    validation : ResidualAnalysis, optional
        Residuals of held-out measurements (``--validate``).
    source : str, optional
        Measurement file name, recorded under ``measurements``.
    extra : dict, optional
        Items added at the top level.
    details : bool
        Include per-configuration and per-point residuals.

    Returns
    -------
    dict
    """
    robot = result.robot if robot is None else robot
    u = result.unknowns
    index = {n: k for k, n in enumerate(u.names)}
    sampling = result.sampling
    parameters = []
    for name, unit, nominal in zip(robot.parameter_names, robot.parameter_units, robot.nominal):
        deviation = float(result.deviations[name])
        estimate = float(nominal + deviation)
        entry = {"name": name, "unit": unit, "nominal": float(nominal), "estimate": estimate,
                 "deviation": deviation}
        if name in index:
            k = index[name]
            half = float(result.ci95[k, 1] - result.ci95[k, 0]) / 2.0
            entry.update(std=float(result.std[k]), ci95=[estimate - half, estimate + half],
                         at_bound=name in result.at_bound, fixed=False)
            if sampling is not None:
                lo, hi = sampling.ci95[k] - result.estimate[k]
                entry["ci95_sampling"] = [estimate + float(lo), estimate + float(hi)]
        else:
            entry.update(std=0.0, ci95=[estimate, estimate], at_bound=False, fixed=True)
        parameters.append(entry)

    stations = []
    for sid, (R, t) in result.station_poses.items():
        entry = {"id": sid, "translation": _floats(t), "rotation": _floats(vector_from_rotation(R) / DEG)}
        if sid in u.station_ids:
            sl = u.station_slice(sid)
            entry["std"] = _floats(result.std[sl])
            if sampling is not None:
                entry["std_sampling"] = _floats(sampling.std[sl])
            entry["known"] = False
        else:
            entry["std"] = [0.0] * 6
            entry["known"] = True
        stations.append(entry)

    tool = []
    for j in range(1, robot.n_points + 1):
        entry = {"point": j, "estimate": _floats(result.tool_points[j - 1])}
        if j in u.point_indices:
            sl = u.point_slice(j)
            entry["std"] = _floats(result.std[sl])
            if sampling is not None:
                entry["std_sampling"] = _floats(sampling.std[sl])
            entry["known"] = False
        else:
            entry["std"] = [0.0, 0.0, 0.0]
            entry["known"] = True
        tool.append(entry)

    residuals = {key: analysis.as_dict(details) for key, analysis in result.residuals.items()}
    if validation is not None:
        residuals["validation"] = validation.as_dict(details)
    if getattr(result, "cross_validation", None) is not None:
        residuals["cv"] = result.cross_validation.as_dict()
    m = result.problem.measurements if result.problem is not None else None
    document = {
        "schema_version": 1,
        "robot": robot_to_dict(robot),
        "parameters": parameters,
        "stations": stations,
        "tool_points": tool,
        "tcp": _floats(result.tcp),
        "sigma": float(result.sigma),
        "chi2_dof": float(result.chi2_dof),
        "dof": int(result.dof),
        "residuals": residuals,
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "plausible": bool(result.plausibility.plausible) if result.plausibility is not None else True,
        "method": result.method,
        "covariance": {"names": list(u.names), "matrix": [_floats(row) for row in result.covariance]},
        "at_bound": sorted(result.at_bound, key=u.names.index),
        "known": list(result.known),
        "fix": list(result.fix),
        "weights": ("isotropic" if result.tracker_noise is None else
                    {"tracker_noise": {"radial_mm": result.tracker_noise[0],
                                       "transverse_mm": result.tracker_noise[1],
                                       "transverse_um_per_m": result.tracker_noise[2]}}),
        "condition": float(result.condition) if np.isfinite(result.condition) else None,
        "warnings": list(result.warnings),
        "outliers": [dict(entry) for entry in result.outliers],
    }
    if result.plausibility is not None:
        document["plausibility"] = result.plausibility.as_dict()
    if result.method == "two-step":
        document["step_iterations"] = {"step1": int(result.step_iterations[0]),
                                       "step2": int(result.step_iterations[1])}
    if m is not None:
        document["measurements"] = {"file": source or m.source, "rows": int(m.n_rows),
                                    "configs": int(m.n_configs), "stations": list(m.station_ids)}
    if sampling is not None:
        document["sampling"] = {"method": sampling.method, "samples": int(sampling.n_samples),
                                "not_converged": int(sampling.n_failed)}
    if extra:
        document.update(extra)
    return document


def _fmt(v, width=10, digits=4):
    return f"{v:{width}.{digits}f}"


def format_tables(result, robot=None, *, validation=None):
    """Plain-text tables: robot parameters (Table 8), tool points (Table 7), stations, residuals (Table 9)."""
    robot = result.robot if robot is None else robot
    u = result.unknowns
    index = {n: k for k, n in enumerate(u.names)}
    sampling = result.sampling
    lines = []
    head = (f"Robot parameters: deviation from nominal, 95 % interval half-width "
            f"(Student t, {result.dof} dof)")
    lines.append(head)
    w = max([4] + [len(unit) for unit in robot.parameter_units])
    removed = dict(u.removed)
    cols = f"{'parameter':<10} {'unit':<{w}} {'nominal':>10} {'deviation':>10} {'ci95 (cov)':>11}"
    if sampling is not None:
        cols += f" {'ci95 (sampling)':>16}"
    lines.append(cols)
    for name, unit, nominal in zip(robot.parameter_names, robot.parameter_units, robot.nominal):
        dev = result.deviations[name]
        if name in index:
            k = index[name]
            half = (result.ci95[k, 1] - result.ci95[k, 0]) / 2.0
            row = f"{name:<10} {unit:<{w}} {nominal:10.3f} {dev:+10.4f}    +-{half:7.4f}"
            if sampling is not None:
                row += f"         +-{sampling.half_width[k]:7.4f}"
            if name in result.at_bound:
                row += "  (at bound)"
        else:
            held = f"(removed: {removed[name]})" if name in removed else "(fixed at nominal)"
            row = f"{name:<10} {unit:<{w}} {nominal:10.3f} {dev:+10.4f}    {held}"
        lines.append(row)

    lines.append("")
    lines.append("Tool points [mm in F], 95 % half-widths")
    lines.append(f"{'point':<6} {'x':>10} {'y':>10} {'z':>10}   {'+-x':>7} {'+-y':>7} {'+-z':>7}")
    for j in range(1, robot.n_points + 1):
        p = result.tool_points[j - 1]
        if j in u.point_indices:
            sl = u.point_slice(j)
            half = (result.ci95[sl, 1] - result.ci95[sl, 0]) / 2.0
            tail = " ".join(f"{h:7.4f}" for h in half)
        else:
            tail = "  (known, nominal)"
        lines.append(f"P{j:<5} {p[0]:10.3f} {p[1]:10.3f} {p[2]:10.3f}   {tail}")

    lines.append("")
    lines.append("Stations (y = t + R p): translation [mm], rotation vector [deg], std")
    for sid, (R, t) in result.station_poses.items():
        rv = vector_from_rotation(R) / DEG
        if sid in u.station_ids:
            sd = result.std[u.station_slice(sid)]
            tail = f"  std t {sd[0]:.3f} {sd[1]:.3f} {sd[2]:.3f} mm, rot {sd[3]:.5f} {sd[4]:.5f} {sd[5]:.5f} deg"
        else:
            tail = "  (known: the robot base frame)"
        lines.append(f"{sid:<6} t = [{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}]  r = [{rv[0]:.4f}, {rv[1]:.4f}, "
                     f"{rv[2]:.4f}]{tail}")

    lines.append("")
    before = result.residuals["before"].overall
    after = result.residuals["after"].overall
    header = f"{'Residuals [mm]':<22} {'before':>9} {'after':>9} {'improvement':>12}"
    if validation is not None:
        header += f" {'validation':>11}"
    lines.append(header)
    rows = [("coordinate-based", "max", "coordinate_max"), ("", "RMS", "coordinate_rms"),
            ("distance-based", "max", "distance_max"), ("", "RMS", "distance_rms")]
    for label, stat, attr in rows:
        b, a = getattr(before, attr), getattr(after, attr)
        factor = f"{b / a:12.1f}" if a > 0 else f"{'-':>12}"
        row = f"{label:<17} {stat:<4} {b:9.4f} {a:9.4f} {factor}"
        if validation is not None:
            row += f" {getattr(validation.overall, attr):11.4f}"
        lines.append(row)

    cv = getattr(result, "cross_validation", None)
    if cv is not None:
        lines.append(f"cross-validation ({cv.k} folds by pose, held-out points; includes the measurement "
                     f"noise): distance RMS {cv.distance_rms:.4f} mm, max {cv.distance_max:.4f} mm")
    lines.extend(format_outliers(result))
    lines.append("")
    steps = ""
    if result.method == "two-step":
        steps = f" (step 1: {result.step_iterations[0]}, step 2: {result.step_iterations[1]})"
    lines.append(f"sigma {result.sigma:.4f} mm, chi2/dof {result.chi2_dof:.4g}, dof {result.dof}, "
                 f"{result.method} method, {result.iterations} iterations{steps}, "
                 f"{'converged' if result.converged else 'NOT converged'}")
    return "\n".join(lines) + "\n"


def format_outliers(result):
    """Lines of the outlier table (none when nothing was flagged or excluded)."""
    if not result.outliers:
        return []
    search = result.outlier_search
    alpha = f", alpha {search.alpha:g}" if search is not None else ""
    lines = ["", f"Outliers (studentised residual, leverage included{alpha}): residual of the fit without them"]
    lines.append(f"{'config':<12} {'point':>5} {'station':<8} {'residual mm':>11} {'statistic':>10} "
                 f"{'threshold':>9}  action")
    for o in result.outliers:
        why = {"point": "", "config": " (whole config)", "user": " (--exclude)"}.get(o.get("level"), "")
        action = ("excluded" if o["excluded"] else "kept") + why
        lines.append(f"{o['config']:<12} {o['point']:>5} {o['station']:<8} {o['residual_mm']:11.4f} "
                     f"{o['statistic']:10.1f} {o.get('threshold', float('nan')):9.1f}  {action}")
    return lines
