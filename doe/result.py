"""The outcome of a design, and SPEC's ``design.json`` document made from it."""

from dataclasses import dataclass, field

import numpy as np

from .plan import Plan

__all__ = ["DesignResult", "design_document"]


@dataclass(eq=False)
class DesignResult:
    """What :func:`doe.design` found, with what the report needs.

    Attributes
    ----------
    plan : doe.plan.Plan
        The plan written: distinct poses [deg or mm] and repeats.
    rho0 : float
        rho0 of the plan [mm] (SPEC, test-pose criterion), whatever the design criterion.
    bound : float
        rho0 [mm] of the relaxed test-pose design over the candidates for the same N
        (:math:`\\sigma\\sqrt{\\Phi(w)/N}`); the certified optimum of the relaxation
        lies in ``[bound * sqrt(bound_efficiency), bound]``.
    efficiency : float
        Certified lower bound on the efficiency of the relaxed design of the
        chosen criterion (equivalence theorem), in [0, 1].
    measurements : int
        N.
    poses : int
        Distinct poses m of the plan.
    sigma : float
        Measurement noise std [mm].
    criterion : str
        ``test-pose``, ``D``, ``A`` or ``E``.
    candidates : int
        Number of candidate poses K.
    time_s : float
        Wall time of the design [s].
    random_rho0 : float
        Median rho0 [mm] of 100 plans of N candidates drawn uniformly.
    d_optimal_rho0 : float
        rho0 [mm] of the D-optimal plan (same N, same m, same machinery).
    unknowns : tuple of str
        Names of the unknowns x.
    test_poses : array, shape (n_test_poses, n_joints), [deg or mm]
    bound_efficiency : float
        Certificate of the relaxed test-pose design behind ``bound``.
    unrefined_rho0 : float
        rho0 [mm] of the exact plan on the candidates, before refinement.
    refined : bool
        Whether the continuous refinement moved the poses.
    plan_criteria : dict
        The plan's D (log det of the parameter covariance / sigma^2), A, E (SPEC units) and
        condition number of the column-scaled information matrix.
    d_optimal_plan : doe.plan.Plan
    relaxation : doe.relaxation.RelaxedDesign
        The relaxed design of the chosen criterion.
    timings : dict
        Seconds per stage.
    messages : list of str
        Solver trouble and fallbacks met on the way.
    """

    plan: Plan
    rho0: float
    bound: float
    efficiency: float
    measurements: int
    poses: int
    sigma: float
    criterion: str
    candidates: int
    time_s: float
    random_rho0: float
    d_optimal_rho0: float
    unknowns: tuple = ()
    test_poses: np.ndarray = None
    bound_efficiency: float = float("nan")
    unrefined_rho0: float = float("nan")
    refined: bool = False
    plan_criteria: dict = field(default_factory=dict)
    d_optimal_plan: Plan = None
    relaxation: object = None
    timings: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    context: object = field(default=None, repr=False)


def _number(x):
    x = float(x)
    return x if np.isfinite(x) else None


def design_document(result):
    """SPEC's ``design.json`` as a dict (``schema_version`` 1).

    Fields: ``rho0``, ``bound`` (mm), ``efficiency``, ``measurements``,
    ``poses``, ``sigma`` (mm), ``criterion``, ``candidates``, ``time_s``,
    ``random_rho0``, ``d_optimal_rho0`` (mm). Non-finite numbers are ``null``.
    """
    return {
        "schema_version": 1,
        "rho0": _number(result.rho0),
        "bound": _number(result.bound),
        "efficiency": _number(result.efficiency),
        "measurements": int(result.measurements),
        "poses": int(result.poses),
        "sigma": _number(result.sigma),
        "criterion": result.criterion,
        "candidates": int(result.candidates),
        "time_s": _number(result.time_s),
        "random_rho0": _number(result.random_rho0),
        "d_optimal_rho0": _number(result.d_optimal_rho0),
        **_feasibility_entry(result),
        # The printed "note:" lines (placements left out, candidates dropped, solver notes), when any.
        **({"notes": [str(m) for m in result.messages]} if result.messages else {}),
    }


def _feasibility_entry(result):
    """``feasibility``: the margins, keep-out boxes and tracker placements every pose meets."""
    f = getattr(result.context, "feasibility", None)
    if f is None:
        return {}
    entry = {"joint_margin": f.joint_margin, "workcell_margin_mm": f.workcell_margin,
             "keep_out": len(f.keep_out), "link_radius_mm": f.link_radius}
    if f.has_trackers:
        entry["acceptance_deg"] = float(f.robot.acceptance_deg)
        entry["trackers"] = [{"station": sid, "position_mm": [float(v) for v in c]}
                             for sid, c in zip(f.station_ids, f.trackers)]
    return {"feasibility": entry}
