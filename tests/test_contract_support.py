"""Helpers of the contract audit (no tests here): an independent reading of SPEC's mathematics.

Everything physical is recomputed from the documents the commands exchange
(the ``robot`` chain inside result.json / truth.json, the CSV files) with plain
4x4 homogeneous matrices, Rodrigues' formula and an SVD rigid fit, without the
project's kinematics, so that the round trips test the contract and not the code.
"""

import csv
import io
import os

import numpy as np

#: SPEC's KR-270 parameters, in model order.
KR270_PARAMETERS = ("px1 py1 phix1 dq2 px2 phix2 phiz2 dq3 px3 pz3 phiz3 dq4 py4 pz4 phiz4 dq5 "
                    "pz5 phiz5").split()


def run_cli(main, argv, capsys):
    """``main(argv)`` in-process: (status, stdout, stderr); argparse's SystemExit gives its code."""
    try:
        status = main([str(a) for a in argv])
    except SystemExit as e:
        status = e.code
    out, err = capsys.readouterr()
    return status, out, err


def listing(directory):
    """Every entry under ``directory`` (hidden temporaries included), as sorted relative paths."""
    out = []
    for root, dirs, files in os.walk(directory):
        for name in dirs + files:
            out.append(os.path.relpath(os.path.join(root, name), directory))
    return sorted(out)


def rotation_deg(axis, angle):
    """Elementary rotation matrix about ``axis`` ('x', 'y', 'z') by ``angle`` [deg]."""
    a = np.radians(angle)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def elementary(kind, a):
    """4x4 matrix of SPEC's ``Tx Ty Tz`` (a [mm]) or ``Rx Ry Rz`` (a [deg])."""
    T = np.eye(4)
    axis = kind[1]
    if kind[0] == "T":
        T["xyz".index(axis), 3] = a
    else:
        T[:3, :3] = rotation_deg(axis, a)
    return T


def flange_transform(robot_doc, q, deviations=None):
    """Base-to-flange 4x4 transform of the chain in ``robot_doc`` at joints ``q`` [deg or mm].

    A joint element is evaluated at ``value + direction * q_k + dq_k`` (SPEC); a
    parameter element at ``value + deviation``. ``deviations`` maps names to
    deviations [mm or deg].
    """
    deviations = deviations or {}
    T = np.eye(4)
    for e in robot_doc["chain"]:
        a = float(e.get("value", 0.0))
        if "joint" in e:
            a += float(e.get("direction", 1)) * float(q[e["joint"] - 1])
        if "param" in e:
            a += float(deviations.get(e["param"], 0.0))
        T = T @ elementary(e["T"], a)
    return T


def rotation_from_vector_deg(v):
    """Rodrigues: rotation matrix of the rotation vector ``v`` [deg]."""
    v = np.radians(np.asarray(v, dtype=float))
    theta = np.linalg.norm(v)
    if theta == 0:
        return np.eye(3)
    k = v / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def vector_from_rotation_deg(R):
    """Rotation vector [deg] of a rotation matrix (angle below 180 deg)."""
    c = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    theta = np.arccos(c)
    if theta < 1e-12:
        return np.degrees(np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(theta))
    return np.degrees(theta * w)


def rigid_fit(x, y):
    """Least-squares rigid motion (R, t) with y ~ t + R x; x, y shape (n, 3) [mm] (Kabsch by SVD)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    cx, cy = x.mean(axis=0), y.mean(axis=0)
    if x.shape[0] < 3:
        return np.eye(3), cy - cx
    U, _, Vt = np.linalg.svd((y - cy).T @ (x - cx))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    return R, cy - R @ cx


def document_model(doc):
    """(robot document, deviations {name: dev}, tool points (n, 3) [mm]) of a result/truth document."""
    deviations = {p["name"]: p["deviation"] for p in doc["parameters"]}
    points = np.array([t["estimate"] for t in sorted(doc["tool_points"], key=lambda t: t["point"])])
    return doc["robot"], deviations, points


def tool_in_flange(robot_doc, points):
    """Tool frame (R, TCP [mm]) in F when the reference points are at ``points`` (SPEC, The TCP).

    The TCP (nominal coordinates ``tcp`` in F) moves with the points by the
    least-squares rigid motion carrying their nominal positions to ``points``.
    """
    R, t = rigid_fit(np.array(robot_doc["tool_points"]), points)
    return R, t + R @ np.array(robot_doc["tcp"], dtype=float)


def tool_pose(robot_doc, q, deviations, points):
    """Tool orientation (3, 3) and TCP position (3,) [mm] in the robot base frame at ``q``."""
    T = flange_transform(robot_doc, q, deviations)
    R_tool, tcp = tool_in_flange(robot_doc, points)
    return T[:3, :3] @ R_tool, T[:3, :3] @ tcp + T[:3, 3]


def predict_rows(robot_doc, deviations, points, stations, q_of_row, point_of_row, station_of_row):
    """SPEC's measurement model y = t_s + R_s (p_F(q) + R_F(q) u_j) [mm] for every row.

    stations : mapping id -> (R (3, 3), t (3,) [mm]).
    """
    out = np.zeros((len(q_of_row), 3))
    cache = {}
    for r, (q, j, s) in enumerate(zip(q_of_row, point_of_row, station_of_row)):
        key = tuple(q)
        if key not in cache:
            cache[key] = flange_transform(robot_doc, q, deviations)
        T = cache[key]
        R_s, t_s = stations[s]
        out[r] = t_s + R_s @ (T[:3, 3] + T[:3, :3] @ points[j - 1])
    return out


def read_measurement_csv(path, n_joints):
    """(q per row (n, n_joints), point (n,), station (n,), xyz (n, 3)) of a SPEC measurement CSV."""
    lines = [ln for ln in open(path).read().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
    q = np.array([[float(r[f"q{k}"]) for k in range(1, n_joints + 1)] for r in rows])
    point = np.array([int(r["point"]) for r in rows])
    station = [r.get("station") or "S1" for r in rows]
    xyz = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    return q, point, station, xyz


def document_stations(doc):
    """Mapping id -> (R, t [mm]) of a result/truth document's ``stations``."""
    return {s["id"]: (rotation_from_vector_deg(s["rotation"]), np.array(s["translation"], float))
            for s in doc["stations"]}


def residual_statistics(e):
    """SPEC residuals of ``e`` (n, 3) [mm]: {coordinate: {max, rms}, distance: {max, rms}}."""
    e = np.asarray(e, float)
    d = np.sqrt(np.sum(e * e, axis=1))
    return {"coordinate": {"max": float(np.max(np.abs(e))), "rms": float(np.sqrt(np.mean(e * e)))},
            "distance": {"max": float(np.max(d)), "rms": float(np.sqrt(np.mean(d * d)))}}


def write_plan(path, q, repeats=None):
    """SPEC plan CSV ``pose,q1..qN,repeats`` with ``q`` (m, n_joints) [deg]."""
    q = np.atleast_2d(q)
    repeats = np.ones(len(q), int) if repeats is None else repeats
    n = q.shape[1]
    lines = [",".join(["pose"] + [f"q{k}" for k in range(1, n + 1)] + ["repeats"])]
    for i, (qi, k) in enumerate(zip(q, repeats), 1):
        lines.append(",".join([str(i)] + [repr(float(v)) for v in qi] + [str(int(k))]))
    path.write_text("\n".join(lines) + "\n")
    return path


def interior_poses(robot_doc, n, rng, margin=10.0):
    """``n`` joint vectors drawn uniformly within the chain's limits shrunk by ``margin`` [deg]."""
    limits = sorted(((e["joint"], e["limits"]) for e in robot_doc["chain"] if "joint" in e))
    lo = np.array([lim[0] + margin for _, lim in limits])
    hi = np.array([lim[1] - margin for _, lim in limits])
    return rng.uniform(lo, hi, size=(n, len(limits)))


def independent_rho0(robot_doc, q, q0, sigma, known=(), fix=(), step=1e-4):
    r"""SPEC's rho0 = sigma sqrt(mean over test poses of trace(J0 M^-1 J0^T)) [mm], by finite differences.

    x = (parameters not in ``fix``, one station's 3 translations [mm] and 3 small rotations [deg]
    unless ``"base"`` in ``known``, 3 coordinates [mm] per tool point unless ``"tool"`` in
    ``known``), at the nominal values with the station at the identity (rho0 does not depend on
    where the station is: the station columns span the rigid motions of the tracker frame).

    Parameters
    ----------
    robot_doc : dict, the robot TOML document
    q : array, shape (N, n_joints), [deg]   one row per measurement (repeats expanded)
    q0 : array, shape (K0, n_joints), [deg]  test poses
    sigma : float, [mm]
    """
    names = [e["param"] for e in robot_doc["chain"] if "param" in e and e["param"] not in fix]
    points0 = np.array(robot_doc["tool_points"], dtype=float)
    n_pts = points0.shape[0]
    columns = [("param", n) for n in names]
    if "base" not in known:
        columns += [("station", k) for k in range(6)]
    if "tool" not in known:
        columns += [("point", (j, c)) for j in range(n_pts) for c in range(3)]

    def state(column, h):
        dev, pts = {}, points0.copy()
        R, t = np.eye(3), np.zeros(3)
        kind, what = column
        if kind == "param":
            dev[what] = h
        elif kind == "station":
            if what < 3:
                t[what] = h
            else:
                dphi = np.zeros(3)
                dphi[what - 3] = h
                R = rotation_from_vector_deg(dphi)
        else:
            pts[what] += h
        return dev, pts, R, t

    def y(column, h):
        dev, pts, R, t = state(column, h)
        rows = []
        for qi in q:
            T = flange_transform(robot_doc, qi, dev)
            rows.append((t + (R @ (T[:3, 3][:, None] + T[:3, :3] @ pts.T)).T).ravel())
        return np.concatenate(rows)

    def tcp(column, h, q_test):
        dev, pts, _, _ = state(column, h)
        return np.concatenate([tool_pose(robot_doc, qt, dev, pts)[1] for qt in q_test])

    H = np.stack([(y(c, step) - y(c, -step)) / (2 * step) for c in columns], axis=1)
    J0 = np.stack([(tcp(c, step, q0) - tcp(c, -step, q0)) / (2 * step) for c in columns], axis=1)
    M = H.T @ H
    return float(sigma * np.sqrt(np.trace(J0 @ np.linalg.solve(M, J0.T)) / len(q0)))


def read_plan_csv(path, n_joints):
    """(q (m, n_joints) [deg], repeats (m,)) of a SPEC plan CSV."""
    rows = list(csv.DictReader(io.StringIO(open(path).read())))
    q = np.array([[float(r[f"q{k}"]) for k in range(1, n_joints + 1)] for r in rows])
    return q, np.array([int(r["repeats"]) for r in rows])
