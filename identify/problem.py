r"""The identification problem of eq. (13): measurement model, residuals, exact linearisation.

.. math::
    y_r = t_s + R_s\,\big(p_F(q_c, \pi) + R_F(q_c, \pi)\, u_j\big), \qquad
    \min_x \sum_r \| L_r\, (y^{meas}_r - y_r(x)) \|^2

for every row r (config c, point j, station s) of a measurement set; this is
eq. (12) written with a station pose ``(R_s, t_s)`` per tracker placement,
linearised exactly (no small-angle assumption on ``R_s``; the erratum to
eqs. 16-18). ``L_r`` whitens row r (:mod:`identify.noise`).

The unknown vector x is laid out by :class:`model.unknowns.Unknowns`: robot
parameter deviations [mm, deg], per station a translation [mm] and a small
rotation [deg] applied in the tracker frame, :math:`R_s \leftarrow
\exp([\delta\phi]_\times) R_s`, per tool point its coordinates in F [mm].
"""

from dataclasses import dataclass

import numpy as np

from model.kinematics import DEG
from model.rotations import rotation_from_vector, skew, vector_from_rotation

__all__ = ["Estimate", "IdentificationProblem"]


@dataclass(frozen=True, eq=False)
class Estimate:
    """A point of the search: robot deviations, station poses and tool points.

    Attributes
    ----------
    deviations : array, shape (n_params,), [mm or deg]
        Deviation of every robot parameter (fixed ones 0), model order.
    station_rotations : array, shape (n_stations, 3, 3)
        ``R_s`` of every station of the measurements (base-to-tracker).
    station_translations : array, shape (n_stations, 3), [mm]
        ``t_s`` of every station.
    tool_points : array, shape (n_points, 3), [mm]
        Reference points in the flange frame F.
    """

    deviations: np.ndarray
    station_rotations: np.ndarray
    station_translations: np.ndarray
    tool_points: np.ndarray

    def replace(self, **changes):
        fields = dict(deviations=self.deviations, station_rotations=self.station_rotations,
                      station_translations=self.station_translations, tool_points=self.tool_points)
        fields.update(changes)
        return Estimate(**fields)


class IdentificationProblem:
    r"""Measurement model of one data set, with its weights and bounds.

    Parameters
    ----------
    robot : Robot
    measurements : Measurements
    unknowns : Unknowns
        Built with ``station_ids = measurements.station_ids`` (or none when the base is known).
    whitening : array, shape (n_rows, 3, 3), [1/mm], or None
        :math:`L_r` of each row; None for isotropic unit weights.
    lower, upper : array, shape (unknowns.size,), optional
        Bounds on x (robot deviations only; ``-inf``/``inf`` elsewhere).
    """

    def __init__(self, robot, measurements, unknowns, whitening=None, lower=None, upper=None):
        self.robot = robot
        self.measurements = measurements
        self.unknowns = unknowns
        self.whitening = whitening
        m = measurements
        self.q = m.q
        self.row_config = m.config
        self.row_point = m.point - 1
        self.row_station = m.station
        self.y = m.xyz
        self.n_rows = m.n_rows
        self.n_obs = 3 * m.n_rows
        n = unknowns.size
        self.lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, float)
        self.upper = np.full(n, np.inf) if upper is None else np.asarray(upper, float)
        self.parameter_columns = np.array([robot.parameter_index(p) for p in unknowns.parameter_names],
                                          dtype=int)
        # Station of x for each measurement station (None when the base is known).
        self.station_of_measurement = [
            (unknowns.station_slice(sid) if sid in unknowns.station_ids else None) for sid in m.station_ids
        ]
        self.parameter_slice = unknowns.parameter_slice
        k0 = unknowns.n_parameters
        k1 = k0 + 6 * len(unknowns.station_ids)
        self.nuisance_slice = slice(k0, unknowns.size)
        self.station_block = slice(k0, k1)
        self.point_block = slice(k1, unknowns.size)
        self._row_points_seen = np.zeros(robot.n_points, dtype=bool)
        self._row_points_seen[np.unique(self.row_point)] = True

    # ------------------------------------------------------------ the model
    def with_observations(self, y):
        """The same problem with other measured coordinates ``y`` (n_rows, 3) [mm] (same weights)."""
        other = object.__new__(IdentificationProblem)
        other.__dict__.update(self.__dict__)
        other.y = np.asarray(y, dtype=float)
        return other

    def with_row_weights(self, weight):
        """The same problem with row r's whitening multiplied by ``weight[r]`` (0 leaves a row out)."""
        other = object.__new__(IdentificationProblem)
        other.__dict__.update(self.__dict__)
        L = self.whitening if self.whitening is not None else np.broadcast_to(np.eye(3), (self.n_rows, 3, 3))
        other.whitening = np.asarray(weight, dtype=float)[:, None, None] * L
        return other

    def points_in_base(self, estimate):
        """:math:`p_F + R_F u_j` of every row: array, shape (n_rows, 3), [mm]."""
        p = self.robot.positions(self.q, estimate.deviations, points=estimate.tool_points)
        return p[self.row_config, self.row_point]

    def predict(self, estimate):
        """Predicted tracker coordinates of every row: array, shape (n_rows, 3), [mm]."""
        p = self.points_in_base(estimate)
        Rs = estimate.station_rotations[self.row_station]
        ts = estimate.station_translations[self.row_station]
        return ts + np.einsum("rab,rb->ra", Rs, p)

    def residuals(self, estimate):
        """Raw residuals :math:`y^{meas} - y(x)`: array, shape (n_rows, 3), [mm]."""
        return self.y - self.predict(estimate)

    def whiten(self, e):
        """:math:`L_r e_r` flattened: array, shape (3 n_rows,)."""
        if self.whitening is None:
            return np.asarray(e).reshape(-1)
        return np.einsum("rab,rb->ra", self.whitening, e).reshape(-1)

    def cost(self, estimate):
        r"""Weighted sum of squares :math:`\sum_r |L_r e_r|^2` (mm² for unit weights)."""
        r = self.whiten(self.residuals(estimate))
        return float(r @ r)

    def linearize(self, estimate, parameters=True):
        r"""Whitened residual and Jacobian at ``estimate``.

        .. math:: r = L\,(y^{meas} - y(x)), \qquad H = L\, \partial y / \partial x

        Parameters
        ----------
        estimate : Estimate
        parameters : bool
            Compute the robot-parameter columns (else they are zero).

        Returns
        -------
        r : array, shape (3 n_rows,)
        H : array, shape (3 n_rows, unknowns.size)
        """
        robot, u = self.robot, estimate.tool_points
        rc, rp, rs = self.row_config, self.row_point, self.row_station
        R_F, o_F = robot.flange_pose(self.q, estimate.deviations)
        R_F_rows = R_F[rc]
        p = o_F[rc] + np.einsum("rab,rb->ra", R_F_rows, u[rp])
        Rs = estimate.station_rotations[rs]
        Rp = np.einsum("rab,rb->ra", Rs, p)
        e = self.y - (estimate.station_translations[rs] + Rp)
        n = self.n_rows
        H = np.zeros((n, 3, self.unknowns.size))
        if parameters and self.unknowns.n_parameters:
            J = robot.parameter_jacobian(self.q, estimate.deviations, points=u)
            J = J[rc, rp][..., self.parameter_columns]
            H[..., self.parameter_slice] = np.einsum("rab,rbp->rap", Rs, J)
        if self.unknowns.station_ids:
            minus_skew = -skew(Rp) * DEG
            for s, sl in enumerate(self.station_of_measurement):
                if sl is None:
                    continue
                rows = rs == s
                H[rows, :, sl.start:sl.start + 3] = np.eye(3)
                H[rows, :, sl.start + 3:sl.stop] = minus_skew[rows]
        if self.unknowns.point_indices:
            RsRF = Rs @ R_F_rows
            for j in self.unknowns.point_indices:
                rows = rp == j - 1
                sl = self.unknowns.point_slice(j)
                H[rows, :, sl] = RsRF[rows]
        if self.whitening is not None:
            e = np.einsum("rab,rb->ra", self.whitening, e)
            H = np.einsum("rab,rbx->rax", self.whitening, H)
        return e.reshape(-1), H.reshape(3 * n, self.unknowns.size)

    # --------------------------------------------------------- the unknowns
    def retract(self, estimate, dx):
        r"""Move ``estimate`` by the step ``dx`` (x layout).

        Robot deviations and tool points add; a station translates by its three
        entries and rotates by :math:`\exp([\delta\phi]_\times)` on the left,
        :math:`\delta\phi` in deg.
        """
        dx = np.asarray(dx, dtype=float)
        dev = estimate.deviations.copy()
        if self.unknowns.n_parameters:
            dev[self.parameter_columns] += dx[self.parameter_slice]
        R = estimate.station_rotations.copy()
        t = estimate.station_translations.copy()
        for s, sl in enumerate(self.station_of_measurement):
            if sl is None:
                continue
            d = dx[sl]
            t[s] = t[s] + d[:3]
            if np.any(d[3:]):
                R[s] = rotation_from_vector(d[3:] * DEG) @ R[s]
        u = estimate.tool_points.copy()
        for j in self.unknowns.point_indices:
            u[j - 1] += dx[self.unknowns.point_slice(j)]
        return Estimate(dev, R, t, u)

    def x_vector(self, estimate):
        """The estimate in x layout: deviations [mm, deg], station translation [mm] and
        rotation vector [deg], tool point coordinates [mm]; array, shape (unknowns.size,)."""
        x = np.zeros(self.unknowns.size)
        if self.unknowns.n_parameters:
            x[self.parameter_slice] = estimate.deviations[self.parameter_columns]
        for s, sl in enumerate(self.station_of_measurement):
            if sl is None:
                continue
            x[sl.start:sl.start + 3] = estimate.station_translations[s]
            x[sl.start + 3:sl.stop] = vector_from_rotation(estimate.station_rotations[s]) / DEG
        for j in self.unknowns.point_indices:
            x[self.unknowns.point_slice(j)] = estimate.tool_points[j - 1]
        return x

    def difference(self, estimate, reference):
        r"""Tangent-space difference ``estimate - reference`` in x layout.

        Stations: translation difference [mm] and :math:`\log(R\,R_{ref}^T)` [deg],
        the left perturbation that :meth:`retract` applies.
        """
        d = self.x_vector(estimate) - self.x_vector(reference)
        for s, sl in enumerate(self.station_of_measurement):
            if sl is None:
                continue
            dR = estimate.station_rotations[s] @ reference.station_rotations[s].T
            d[sl.start + 3:sl.stop] = vector_from_rotation(dR) / DEG
        return d

    def project(self, estimate):
        """``estimate`` with its robot deviations clipped into the bounds."""
        if not self.unknowns.n_parameters:
            return estimate
        dev = estimate.deviations.copy()
        cols = self.parameter_columns
        dev[cols] = np.clip(dev[cols], self.lower[self.parameter_slice], self.upper[self.parameter_slice])
        return estimate.replace(deviations=dev)
