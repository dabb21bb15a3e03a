"""robocal.doe: design of calibration experiments (the paper's Sections 6 and 7.2).

``doe.design(robot, ...)`` chooses the measurement poses that minimise the
test-pose criterion rho0 (or D, A, E) and returns a :class:`DesignResult`;
``doe.design_document(result)`` is SPEC's ``design.json``. Plans are read and
written with :mod:`doe.plan`, rho0 of any plan comes from :mod:`doe.information`;
``doe.Feasibility.build(robot, joint_margin=, workcell_margin=, trackers=)`` is what
every pose must meet (``design(..., feasibility=)``).

Attributes are imported on first use so that the command line starts fast.
"""

import importlib

__all__ = ["design", "DesignResult", "design_document", "generate_candidates", "read_candidates",
           "Plan", "read_plan", "plan_to_csv", "plan_rho0", "build_relaxation", "solve_relaxation",
           "make_criterion", "minimum_poses", "tradeoff", "smallest_measurements", "Feasibility"]

_WHERE = {
    "design": "optimal_design", "minimum_poses": "optimal_design", "tradeoff": "optimal_design",
    "smallest_measurements": "optimal_design",
    "DesignResult": "result", "design_document": "result",
    "generate_candidates": "candidates", "read_candidates": "candidates",
    "Plan": "plan", "read_plan": "plan", "plan_to_csv": "plan",
    "plan_rho0": "information",
    "build_relaxation": "relaxation", "solve_relaxation": "relaxation",
    "make_criterion": "criteria",
    "Feasibility": "feasibility",
}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_WHERE))
