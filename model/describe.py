"""What ``python -m model show`` prints: a robot's parameters, joints, tool and identifiability."""

from .identifiability import check_identifiability
from .robot_file import robot_to_dict

__all__ = ["describe_robot", "format_description"]


def describe_robot(robot):
    """JSON-ready description of ``robot`` (mm and deg)."""
    from .unknowns import Unknowns

    bounds = robot.parameter_bounds
    check = check_identifiability(robot)
    ng = robot.nongeometric
    nongeometric = None
    if ng is not None:
        nongeometric = {"gravity_joints": list(ng.gravity_joints),
                        "harmonics": [list(h) for h in ng.harmonics],
                        "torques": "lumped unit mass at the wrist" if ng.lumped else "link masses and payload",
                        "removed": [{"name": n, "reason": r} for n, r in Unknowns.build(robot).removed]}
    return {
        "name": robot.name,
        "description": robot.description,
        "source": robot.source,
        "parameters": [
            {"name": n, "unit": u, "nominal": float(v),
             "bounds": list(bounds[n]) if n in bounds else None}
            for n, u, v in zip(robot.parameter_names, robot.parameter_units, robot.nominal)
        ],
        "joints": [
            {"joint": k + 1, "type": t, "transform": e.transform, "direction": int(e.direction),
             "unit": e.unit, "limits": list(e.limits)}
            for k, (t, e) in enumerate(zip(robot.joint_types, robot.joint_elements))
        ],
        "tool_points": robot_to_dict(robot)["tool_points"],
        "tcp": [float(v) for v in robot.tcp],
        "test_pose": None if robot.test_pose is None else [float(v) for v in robot.test_pose],
        "workcell": robot_to_dict(robot).get("workcell"),
        "known": list(robot.known),
        "nongeometric": nongeometric,
        "identifiability": {
            "unknowns": len(check.names),
            "rank": check.rank,
            "full_rank": check.full_rank,
            "dependent": [[{"name": n, "coefficient": c} for n, c in combo] for combo in check.dependent],
            "summary": check.summary(),
        },
    }


def format_description(info):
    """Plain-text tables of :func:`describe_robot`'s output."""
    lines = [f"robot {info['name']}: {info['description']}", f"  from {info['source']}", "",
             f"{'parameter':<10} {'unit':<4} {'nominal':>12} {'bounds':>20}"]
    for p in info["parameters"]:
        b = "" if p["bounds"] is None else f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]"
        lines.append(f"{p['name']:<10} {p['unit']:<4} {p['nominal']:>12.4f} {b:>20}")
    lines += ["", f"{'joint':<6} {'type':<10} {'axis':<4} {'dir':>4} {'limits':>22}"]
    for j in info["joints"]:
        lo, hi = j["limits"]
        limits = f"[{lo:g}, {hi:g}] {j['unit']}"
        lines.append(f"q{j['joint']:<5} {j['type']:<10} {j['transform']:<4} {j['direction']:>+4d} {limits:>22}")
    lines += ["", "tool points in F [mm]:"]
    for k, p in enumerate(info["tool_points"], 1):
        lines.append(f"  t{k}: {p[0]:10.3f} {p[1]:10.3f} {p[2]:10.3f}")
    t = info["tcp"]
    lines.append(f"  tcp: {t[0]:10.3f} {t[1]:10.3f} {t[2]:10.3f}")
    if info["test_pose"] is not None:
        lines.append("test pose [deg]: " + ", ".join(f"{v:g}" for v in info["test_pose"]))
    if info["workcell"] is not None:
        lines.append(f"work cell [mm]: min {info['workcell']['min']}, max {info['workcell']['max']}")
    lines.append("known groups: " + (", ".join(info["known"]) or "none"))
    ng = info.get("nongeometric")
    if ng is not None:
        gravity = ", ".join(map(str, ng["gravity_joints"])) or "none"
        lines.append(f"non-geometric: gravity compliance of joints {gravity} ({ng['torques']}); "
                     f"{len(ng['harmonics'])} harmonic term pair(s)")
        for r in ng["removed"]:
            lines.append(f"  {r['name']} removed: it {r['reason']}")
    lines += ["", info["identifiability"]["summary"]]
    return "\n".join(lines)
