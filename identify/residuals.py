r"""Residual analysis (SPEC, Residuals; paper Table 9).

Coordinate-based: every x, y, z residual, :math:`\mathrm{rms} = \sqrt{\mathrm{mean}(e^2)}`,
:math:`\max |e|`. Distance-based: the Euclidean norm of each point's residual,
:math:`\mathrm{rms} = \sqrt{\mathrm{mean}(|e|^2)}`, :math:`\max |e|`. Residuals are
in the tracker frame of their station, in mm, unweighted.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["ResidualSummary", "ResidualAnalysis", "summarize", "analyse_residuals"]


@dataclass(frozen=True)
class ResidualSummary:
    """Max and RMS of a set of point residuals [mm]."""

    coordinate_max: float
    coordinate_rms: float
    distance_max: float
    distance_rms: float
    n_points: int

    def as_dict(self):
        return {"coordinate": {"max": self.coordinate_max, "rms": self.coordinate_rms},
                "distance": {"max": self.distance_max, "rms": self.distance_rms}}


def summarize(e):
    """:class:`ResidualSummary` of residuals ``e`` (n, 3) [mm]."""
    e = np.asarray(e, dtype=float).reshape(-1, 3)
    if e.shape[0] == 0:
        return ResidualSummary(0.0, 0.0, 0.0, 0.0, 0)
    d2 = np.einsum("ij,ij->i", e, e)
    return ResidualSummary(float(np.max(np.abs(e))), float(np.sqrt(np.mean(e * e))),
                           float(np.sqrt(np.max(d2))), float(np.sqrt(np.mean(d2))), int(e.shape[0]))


@dataclass(frozen=True, eq=False)
class ResidualAnalysis:
    """Residuals of one fit, overall, per configuration and per tool point.

    Attributes
    ----------
    residuals : array, shape (n_rows, 3), [mm]
    overall : ResidualSummary
    config_ids : tuple of str
        Configurations with at least one row, in file order.
    by_configuration : array, shape (n_configs, 4), [mm]
        Columns coordinate max, coordinate rms, distance max, distance rms.
    config_counts : array of int, shape (n_configs,)
    per_point : list of (point index, ResidualSummary)
    """

    residuals: np.ndarray
    overall: ResidualSummary
    config_ids: tuple
    by_configuration: np.ndarray
    config_counts: np.ndarray
    per_point: list

    @property
    def per_configuration(self):
        """List of (config id, ResidualSummary)."""
        return [(c, ResidualSummary(*(float(v) for v in row), int(n)))
                for c, row, n in zip(self.config_ids, self.by_configuration, self.config_counts)]

    def as_dict(self, details=True):
        out = self.overall.as_dict()
        if details:
            out["per_configuration"] = [
                {"config": c, "coordinate": {"max": float(a), "rms": float(b)},
                 "distance": {"max": float(d), "rms": float(e)}}
                for c, (a, b, d, e) in zip(self.config_ids, self.by_configuration)]
            out["per_point"] = [{"point": j, **s.as_dict()} for j, s in self.per_point]
        return out


def analyse_residuals(e, measurements):
    """:class:`ResidualAnalysis` of residuals ``e`` (n_rows, 3) [mm] of ``measurements``' rows."""
    e = np.asarray(e, dtype=float).reshape(-1, 3)
    m = measurements
    counts = np.bincount(m.config, minlength=m.n_configs)
    present = np.flatnonzero(counts)
    order = np.argsort(m.config, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts[present])[:-1]]).astype(int)
    es = e[order]
    d2 = np.einsum("ij,ij->i", es, es)
    coord_max = np.maximum.reduceat(np.max(np.abs(es), axis=1), starts) if es.size else np.zeros(0)
    dist_max = np.sqrt(np.maximum.reduceat(d2, starts)) if es.size else np.zeros(0)
    sum_d2 = np.add.reduceat(d2, starts) if es.size else np.zeros(0)
    n = counts[present]
    table = np.stack([coord_max, np.sqrt(sum_d2 / (3 * n)), dist_max, np.sqrt(sum_d2 / n)], axis=1)
    per_point = [(int(j), summarize(e[m.point == j])) for j in np.unique(m.point)]
    return ResidualAnalysis(e, summarize(e), tuple(m.config_ids[c] for c in present), table, n, per_point)
