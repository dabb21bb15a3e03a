"""robocal.identify: robot geometry, tracker stations and tool points from measurements.

``identify(robot, measurements, options)`` (settings in one frozen
:class:`IdentifyOptions`) solves eq. (13) (weighted least squares,
bounds through qpsolvers) and says how well everything is known;
``read_measurements`` reads SPEC's measurement CSV; ``result_document`` gives
SPEC's ``result.json``.
"""

from .identification import METHODS, identify
from .measurements import (Measurements, MeasurementWarning, check_measurements, measurements_to_csv,
                           parse_measurements, read_measurements)
from .options import IdentifyOptions
from .result import IdentificationResult

__all__ = [
    "METHODS", "IdentificationResult", "IdentifyOptions", "Measurements", "MeasurementWarning", "check_measurements",
    "identify", "measurements_to_csv", "parse_measurements", "read_measurements", "result_document",
    "validation_residuals",
]


def __getattr__(name):  # report and validation on first use (keeps the package light)
    if name == "result_document":
        from .report import result_document
        return result_document
    if name == "validation_residuals":
        from .validation import validation_residuals
        return validation_residuals
    raise AttributeError(name)
