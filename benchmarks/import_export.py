"""Robot import and export: time of each step and the round-trip accuracy at 1000 configurations.

Imports the shipped UR-type URDF and DH table, identifies a simulated calibration
(deviations 0.5 mm / 0.1 deg, sigma 0.001 mm), exports it to URDF and TOML and
compares, at 1000 random configurations, the flange of the exported URDF (read
by yourdfpy) and of the exported TOML (read by model.load_robot) with the
identified robot's. Run after installing: ``python benchmarks/import_export.py``.
"""

import json
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np


def _timed(label, function, *args):
    t = time.perf_counter()
    out = function(*args)
    print(f"{label:<42} {time.perf_counter() - t:8.3f} s")
    return out


def main():
    import model
    from doe.__main__ import main as doe_main
    from identify.__main__ import main as identify_main
    from identify.compensate import model_from_result
    from model.__main__ import main as model_main
    from model.identifiability import random_configurations

    examples = Path(str(resources.files("model.examples")))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        quiet = lambda main, argv: main([str(a) for a in argv])  # noqa: E731
        _timed("model import ur5.urdf (whole, yourdfpy's import incl.)", quiet, model_main,
               ["import", examples / "ur5.urdf", "--tool", examples / "ur5_tool.toml", "-o", d / "ur5.toml"])
        _timed("model import ur5_dh.csv (whole command)", quiet, model_main,
               ["import", examples / "ur5_dh.csv", "--tool", examples / "ur5_tool.toml", "-o", d / "dh.toml"])
        robot = model.load_robot(d / "ur5.toml")
        q = random_configurations(robot, 40, np.random.default_rng(1))
        lines = ["pose," + ",".join(f"q{k}" for k in range(1, 7)) + ",repeats"]
        lines += [f"{i + 1}," + ",".join(f"{v:.6f}" for v in qk) + ",1" for i, qk in enumerate(q)]
        (d / "plan.csv").write_text("\n".join(lines) + "\n")
        quiet(doe_main, ["simulate", d / "plan.csv", "--robot", d / "ur5.toml", "-o", d / "meas.csv",
                         "--deviation-std", "0.5,0.1", "--sigma", "0.001", "--seed", "2"])
        quiet(identify_main, [d / "meas.csv", "--robot", d / "ur5.toml", "-o", d / "result.json"])
        _timed("identify export --format urdf", quiet, identify_main,
               ["export", d / "result.json", "--format", "urdf", "-o", d / "cal.urdf"])
        _timed("identify export --format toml", quiet, identify_main,
               ["export", d / "result.json", "--format", "toml", "-o", d / "cal.toml"])
        identified = model_from_result(json.loads((d / "result.json").read_text())).identified_robot()
        q = random_configurations(identified, 1000, np.random.default_rng(3))
        R, o = identified.flange_pose(q)
        import yourdfpy

        urdf = yourdfpy.URDF.load(str(d / "cal.urdf"), build_scene_graph=True, load_meshes=False)
        worst = 0.0
        for qk, ok in zip(q, o):
            urdf.update_cfg(dict(zip(urdf.actuated_joint_names, np.radians(qk))))
            worst = max(worst, np.linalg.norm(urdf.get_transform("tool0", "base_link")[:3, 3] * 1000 - ok))
        print(f"exported URDF flange vs identified, max over 1000 configs: {worst:.3g} mm")
        loaded = model.load_robot(d / "cal.toml")
        print(f"exported TOML flange vs identified, max over 1000 configs: "
              f"{np.max(np.abs(loaded.flange_pose(q)[1] - o)):.3g} mm")
        dh = model.load_robot(d / "dh.toml")
        print(f"DH import vs URDF import, flange, max over 1000 configs: "
              f"{np.max(np.abs(dh.flange_pose(q)[1] - robot.flange_pose(q)[1])):.3g} mm")


if __name__ == "__main__":
    main()
