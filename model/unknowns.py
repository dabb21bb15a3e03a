r"""The unknowns x = (pi, b, t) of identification and design, addressed by name.

``pi``: the robot parameters being calibrated (model order, less the fixed
ones); ``b``: per tracker station ``S.tx S.ty S.tz S.rx S.ry S.rz``; ``t``:
per tool point ``tJ.x tJ.y tJ.z``; less the groups that are known (SPEC,
test-pose criterion).

The measurement model is :math:`y_{ij} = t_s + R_s\,(p_F(q_i) + R_F(q_i)\,u_j)`;
a station's small rotation :math:`\delta\phi` [deg] acts in the tracker frame,
:math:`R_s \leftarrow \exp([\delta\phi]_\times) R_s`.
"""

from dataclasses import dataclass

import numpy as np

from .errors import UnknownParameterError, UserError
from .kinematics import DEG
from .rotations import skew
from .tool import moved_tcp, tcp_sensitivity

__all__ = ["Unknowns", "parse_known", "measurement_jacobian", "test_pose_jacobian"]

STATION_SUFFIXES = ("tx", "ty", "tz", "rx", "ry", "rz")
POINT_SUFFIXES = ("x", "y", "z")


def parse_known(text):
    """``none``, ``base``, ``tool`` or ``base,tool`` -> tuple of groups."""
    text = text.strip()
    if text == "none":
        return ()
    groups = tuple(g.strip() for g in text.split(","))
    if not groups or any(g not in ("base", "tool") for g in groups) or len(set(groups)) != len(groups):
        raise UserError(f"--known {text!r}: expected none, base, tool or base,tool")
    return groups


@dataclass(frozen=True)
class Unknowns:
    """Names and layout of the unknown vector x.

    Attributes
    ----------
    parameter_names : tuple of str
        Robot parameters estimated, in model order.
    station_ids : tuple of str
        Stations whose pose is estimated (empty when the base is known).
    point_indices : tuple of int
        1-based tool points estimated (empty when the tool is known).
    removed : tuple of (str, str)
        Non-geometric terms held at nominal because they duplicate other unknowns
        (name, reason: ``"duplicates +1.00*dq2"``), found by
        :func:`model.identifiability.duplicated_terms`.
    """

    parameter_names: tuple
    station_ids: tuple
    point_indices: tuple
    removed: tuple = ()

    @classmethod
    def build(cls, robot, known=None, fix=(), station_ids=("S1",)):
        """Unknowns of ``robot``: ``known`` groups (default the robot file's), ``fix`` names held."""
        known = robot.known if known is None else tuple(known)
        fix = set(fix)
        for name in fix:
            if name not in robot.parameter_names:
                raise UnknownParameterError(name, robot.parameter_names)
        names = tuple(n for n in robot.parameter_names if n not in fix)
        stations = () if "base" in known else tuple(station_ids)
        points = () if "tool" in known else tuple(range(1, robot.n_points + 1))
        unknowns = cls(names, stations, points)
        if set(names) & set(robot.nongeometric_parameter_names):
            from .identifiability import duplicated_terms

            removed = duplicated_terms(robot, unknowns)
            if removed:
                unknowns = cls(tuple(n for n in names if n not in removed), stations, points,
                               tuple(removed.items()))
        return unknowns

    @property
    def names(self):
        out = list(self.parameter_names)
        for s in self.station_ids:
            out += [f"{s}.{x}" for x in STATION_SUFFIXES]
        for j in self.point_indices:
            out += [f"t{j}.{x}" for x in POINT_SUFFIXES]
        return tuple(out)

    @property
    def size(self):
        return len(self.parameter_names) + 6 * len(self.station_ids) + 3 * len(self.point_indices)

    @property
    def n_parameters(self):
        return len(self.parameter_names)

    def station_slice(self, station_id):
        s = self.station_ids.index(station_id)
        start = self.n_parameters + 6 * s
        return slice(start, start + 6)

    def point_slice(self, point):
        j = self.point_indices.index(point)
        start = self.n_parameters + 6 * len(self.station_ids) + 3 * j
        return slice(start, start + 3)

    @property
    def parameter_slice(self):
        return slice(0, self.n_parameters)

    def index(self, name):
        try:
            return self.names.index(name)
        except ValueError:
            raise UnknownParameterError(name, self.names) from None


def measurement_jacobian(robot, q, unknowns, *, deviations=None, tool_points=None,
                         station_of_config=None, station_poses=None):
    r"""Jacobian :math:`H_{ij} = \partial y_{ij} / \partial x` for K configurations.

    Parameters
    ----------
    q : array, shape (K, n_joints), [deg or mm]
    unknowns : Unknowns
    deviations : mapping or array, optional
        Current robot parameter deviations [mm or deg].
    tool_points : array, shape (n_points, 3), [mm], optional
        Current reference points in F (default: nominal).
    station_of_config : array of int, shape (K,), optional
        Index into ``station_poses`` for each configuration (default all 0).
    station_poses : list of (R (3, 3), t (3,) [mm]), optional
        Base-to-tracker transforms; default one station at identity.

    Returns
    -------
    H : array, shape (K, n_points, 3, unknowns.size), [mm per unit of each unknown]
    """
    q = robot.check_joints(q)
    K = q.shape[0]
    u = robot.tool_points if tool_points is None else np.asarray(tool_points, float)
    one_station_at_base = station_poses is None                 # R_s = I: no rotation to apply
    if station_poses is None:
        station_poses = [(np.eye(3), np.zeros(3))]
    if station_of_config is None:
        station_of_config = np.zeros(K, dtype=int)
    station_of_config = np.asarray(station_of_config, dtype=int)
    Rs = np.stack([np.asarray(R, float) for R, _ in station_poses])[station_of_config]  # (K,3,3)

    n_pts = u.shape[0]
    H = np.zeros((K, n_pts, 3, unknowns.size))
    R_F, o_F = robot.flange_pose(q, deviations)
    if unknowns.n_parameters:
        J = robot.parameter_jacobian(q, deviations, points=u)
        cols = [robot.parameter_index(n) for n in unknowns.parameter_names]
        if cols == list(range(cols[0], cols[0] + len(cols))):
            cols = slice(cols[0], cols[0] + len(cols))                   # a view, not a copy
        if one_station_at_base:
            H[..., unknowns.parameter_slice] = J[..., cols]
        else:
            H[..., unknowns.parameter_slice] = np.einsum("kab,knbp->knap", Rs, J[..., cols])
    if unknowns.station_ids:
        p_base = o_F[:, None, :] + np.einsum("kab,nb->kna", R_F, u)       # (K, n, 3)
        Rp = np.einsum("kab,knb->kna", Rs, p_base)                           # R_s p
        block = np.zeros((K, n_pts, 3, 6))
        block[..., :3] = np.eye(3)
        block[..., 3:] = -skew(Rp) * DEG
        for s, sid in enumerate(unknowns.station_ids):
            mask = station_of_config == s
            H[mask, :, :, unknowns.station_slice(sid)] = block[mask]
    if unknowns.point_indices:
        RsRF = R_F if one_station_at_base else Rs @ R_F
        for j in unknowns.point_indices:
            H[:, j - 1, :, unknowns.point_slice(j)] = RsRF
    return H


def test_pose_jacobian(robot, q0, unknowns, *, deviations=None, tool_points=None):
    r"""Jacobian :math:`J_0 = \partial p_{TCP}(q_0) / \partial x` in the robot base frame.

    Zero columns for the stations; tool-point columns :math:`R_F(q_0)\,\partial tcp/\partial u_j`
    as the TCP moves with the points.
    With ``tool_points`` (current estimates [mm] in F) the TCP is the nominal one
    moved with them (:func:`~model.tool.moved_tcp`), and the derivatives are taken there.

    Returns
    -------
    array, shape (K0, 3, unknowns.size)
    """
    q0 = robot.check_joints(q0)
    if tool_points is None:
        u, tcp = robot.tool_points, robot.tcp
    else:
        # The TCP moved with the current points (SPEC); exact for a rigidly moved tool.
        u = np.asarray(tool_points, float)
        tcp = moved_tcp(robot.tool_points, robot.tcp, u)
    J0 = np.zeros((q0.shape[0], 3, unknowns.size))
    if unknowns.n_parameters:
        J = robot.parameter_jacobian(q0, deviations, points=tcp[None, :])[:, 0]
        cols = [robot.parameter_index(n) for n in unknowns.parameter_names]
        J0[:, :, unknowns.parameter_slice] = J[..., cols]
    if unknowns.point_indices:
        R_F, _ = robot.flange_pose(q0, deviations)
        S = tcp_sensitivity(u, tcp)
        for j in unknowns.point_indices:
            J0[:, :, unknowns.point_slice(j)] = R_F @ S[:, j - 1, :]
    return J0
