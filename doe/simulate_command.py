"""``python -m doe simulate PLAN.csv -o MEAS.csv ...``: one synthetic measurement campaign."""

import json

import numpy as np

from model.cli_support import check_outputs, robot_input, write_files_atomic
from model.errors import UserError
from model.ranges import MAX_DEVIATION_DEG, MAX_SIGMA_MM, check_number

__all__ = ["run", "parse_number_list"]


def parse_number_list(text, count, flag, what, limits=None):
    """``"a,b,c"`` -> tuple of ``count`` floats >= 0, or a UserError naming ``flag``; ``limits``
    (one ``(largest, unit)`` per entry) refuse values that are not physically sensible."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"{flag} {text!r}: expected {what}") from None
    if len(values) != count or not all(np.isfinite(v) and v >= 0 for v in values):
        raise UserError(f"{flag} {text!r}: expected {what}")
    for v, (largest, unit) in zip(values, limits or ()):
        if v > largest:
            raise UserError(f"{flag} {text!r}: {v:g} {unit} is not physically sensible (at most {largest:g} "
                            f"{unit}); expected {what}")
    return values


def run(args):
    from model import load_robot

    from .plan import check_plan, read_plan
    from .simulate import DEFAULT_DEVIATION_STD, simulate, truth_document
    from identify.measurements import measurements_to_csv

    check_outputs([("-o", args.output), ("--truth", args.truth)],
                  [("plan", args.plan), robot_input(args.robot)])
    robot = load_robot(args.robot)
    from model.units import units_from_args

    plan = read_plan(args.plan, robot, units_from_args(args))
    check_plan(plan, robot, args.plan, "python -m doe simulate")
    tracker = None
    if args.tracker_noise is not None:
        tracker = parse_number_list(args.tracker_noise, 3, "--tracker-noise",
                                    "A,B,C >= 0 (radial mm, transverse mm, transverse um per m)",
                                    [(MAX_SIGMA_MM, "mm"), (MAX_SIGMA_MM, "mm"), (1e6, "um per m")])
    sigma = 0.01 if args.sigma is None else args.sigma
    check_number(sigma, MAX_SIGMA_MM, f"--sigma {args.sigma}", "mm", nonnegative=True)
    deviation_std = DEFAULT_DEVIATION_STD
    if args.deviation_std is not None:
        count = 3 if args.deviation_std.count(",") == 2 else 2
        deviation_std = parse_number_list(args.deviation_std, count, "--deviation-std",
                                          "MM,DEG[,NONGEOMETRIC_DEG] >= 0 (std of length and angle "
                                          "deviations, spread of the non-geometric terms)",
                                          [(MAX_SIGMA_MM, "mm"), (MAX_DEVIATION_DEG, "deg"), (MAX_DEVIATION_DEG, "deg")])
    nongeometric_std = None
    if args.nongeometric_std is not None:
        if len(deviation_std) == 3:
            raise UserError("--nongeometric-std and a third --deviation-std entry both set the spread of the "
                            "non-geometric terms; give one")
        nongeometric_std = parse_number_list(args.nongeometric_std, 1, "--nongeometric-std",
                                             "DEG >= 0 (harmonic amplitude, largest gravity deflection)",
                                             [(MAX_DEVIATION_DEG, "deg")])[0]
    rng = np.random.default_rng(args.seed)
    measurements, truth = simulate(robot, plan, rng=rng, sigma=sigma, tracker_noise=tracker,
                                   deviation_std=deviation_std, stations=args.stations,
                                   missing=args.missing, nongeometric_std=nongeometric_std)
    noise = (f"sigma {sigma} mm" if tracker is None else
             f"tracker noise radial {tracker[0]} mm, transverse {tracker[1]} mm + {tracker[2]} um/m")
    comment = (f"simulated by python -m doe simulate {args.plan} --robot {args.robot} --seed {args.seed}\n"
               f"{noise}; deviation std {deviation_std[0]} mm, {deviation_std[1]} deg; "
               + (f"non-geometric spread {truth.info['nongeometric_std']} deg; " if robot.nongeometric else "")
               + f"{len(measurements.station_ids)} station(s); {truth.info['rows_dropped']} point(s) missing"
               + ("; stations and points from the plan" if plan.has_stations else ""))
    csv_text = measurements_to_csv(measurements, comment=comment)
    truth_text = None
    if args.truth:
        doc = truth_document(truth)
        doc["simulation"].update({"plan": str(args.plan), "seed": args.seed})
        truth_text = json.dumps(doc, indent=2) + "\n"
    write_files_atomic([(args.output, csv_text)] + ([(args.truth, truth_text)] if truth_text is not None else []))
    print(f"{args.output}: {measurements.n_configs} measurements, {measurements.n_rows} points "
          f"({truth.info['rows_dropped']} missing"
          + (f", {truth.info['not_visible']} not visible as the plan says" if plan.has_stations else "")
          + f"), {len(measurements.station_ids)} station(s), {noise}"
          + (f"; true values in {args.truth}" if args.truth else ""))
    return 0
