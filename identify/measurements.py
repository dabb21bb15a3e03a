"""Measurement sets: SPEC's measurement CSV in memory.

``config,q1..qN,point,x,y,z[,station]``: one row per measured reference point.
"""

from dataclasses import dataclass

import numpy as np

__all__ = ["Measurements", "measurements_to_csv"]


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured reference-point positions, one row per point.

    Attributes
    ----------
    config_ids : tuple of str, length n_configs
        Id of each measurement (a visit of one configuration).
    q : array, shape (n_configs, n_joints), [deg or mm]
        Joint values as the controller reports them.
    station_ids : tuple of str, length n_stations
        Tracker placements, in order of first appearance (``("S1",)`` when the file has none).
    config : array of int, shape (n_rows,)
        Index into ``config_ids`` of each row.
    point : array of int, shape (n_rows,)
        1-based tool reference point of each row.
    station : array of int, shape (n_rows,)
        Index into ``station_ids`` of each row.
    xyz : array, shape (n_rows, 3), [mm]
        Measured position in that station's tracker frame.
    source : str
        File name (or ``<memory>``), for messages.
    has_station_column : bool
        Whether the CSV had a ``station`` column.
    """

    config_ids: tuple
    q: np.ndarray
    station_ids: tuple
    config: np.ndarray
    point: np.ndarray
    station: np.ndarray
    xyz: np.ndarray
    source: str = "<memory>"
    has_station_column: bool = False

    @property
    def n_configs(self):
        return len(self.config_ids)

    @property
    def n_rows(self):
        return self.xyz.shape[0]


def measurements_to_csv(measurements, comment=None):
    """SPEC CSV text of ``measurements`` (station column when there are several stations)."""
    m = measurements
    n_joints = m.q.shape[1]
    with_station = m.has_station_column or len(m.station_ids) > 1
    header = ["config"] + [f"q{k}" for k in range(1, n_joints + 1)] + ["point", "x", "y", "z"]
    if with_station:
        header.append("station")
    lines = []
    if comment:
        lines += [f"# {line}" for line in comment.splitlines()]
    lines.append(",".join(header))
    for r in range(m.n_rows):
        c = m.config[r]
        cells = [m.config_ids[c]] + [repr(float(v)) for v in m.q[c]] + [str(int(m.point[r]))]
        cells += [f"{v:.6f}" for v in m.xyz[r]]
        if with_station:
            cells.append(m.station_ids[m.station[r]])
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"
