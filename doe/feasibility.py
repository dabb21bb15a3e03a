r"""Poses a cell can run: joint margins, the work cell, keep-out boxes, link capsules, line of sight.

.. math::
    q^{\min} + \delta \le q \le q^{\max} - \delta, \qquad
    p^{\min} + \mu \le p_j(q) \le p^{\max} - \mu, \qquad
    p_j(q) \notin B_b, \qquad \mathrm{dist}(L_l(q), B_b) \ge r

for every reference point j, keep-out box b and link l, a link being the
segment :math:`L_l` between consecutive joint origins from the second joint
on (and from the last joint to the flange) with radius r (``link_radius``).
Point j is *visible* from a tracker at c when

.. math::
    \hat n_j \cdot \frac{c - p_j}{\|c - p_j\|} \ge \cos\alpha, \qquad
    \mathrm{dist}([p_j, c], L_l) \ge r \ \ \text{for the links before the last two joints}

(:math:`\hat n_j = R_F(q)\,n_j` the reflector's axis, :math:`\alpha` the
acceptance angle). Only visible points carry information; a (pose, station)
pair needs one visible point. One :class:`Feasibility` serves the candidates,
the refinement, ``doe simulate`` and ``doe evaluate``.
"""

from dataclasses import dataclass, field

import numpy as np

from model.errors import UserError

__all__ = ["Feasibility", "segment_box_distance", "segment_segment_distance", "parse_tracker",
           "DEFAULT_JOINT_MARGIN"]

#: default margin inside the joint limits [deg for revolute, mm for prismatic joints]
DEFAULT_JOINT_MARGIN = 2.0


def parse_tracker(text):
    """``"X,Y,Z"`` [mm, robot base frame] -> array (3,), or a UserError naming ``--tracker``."""
    try:
        c = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise UserError(f"--tracker {text!r}: expected X,Y,Z in mm (robot base frame)") from None
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise UserError(f"--tracker {text!r}: expected three finite numbers X,Y,Z in mm (robot base frame)")
    return c


def box_signed_distance(p, lo, hi):
    r"""Signed distance [mm] of points p (..., 3) to the box [lo, hi]: negative inside.

    .. math:: d = \|\max(e, 0)\| + \min(\max_k e_k, 0), \quad e = |p - c| - h
    """
    c, h = (lo + hi) / 2.0, (hi - lo) / 2.0
    e = np.abs(p - c) - h
    return np.linalg.norm(np.maximum(e, 0.0), axis=-1) + np.minimum(np.max(e, axis=-1), 0.0)


def segment_box_distance(a, b, lo, hi, iterations=50):
    r"""Smallest signed distance [mm] from the segments [a, b] (..., 3) to the box [lo, hi].

    .. math:: \min_{t \in [0, 1]} d_B(a + t\,(b - a))

    :math:`d_B` is convex (the box is), so a golden-section search on t finds the
    minimum (interval shrunk to :math:`0.618^{50} \approx 4\cdot10^{-11}` of the segment);
    the end points are candidates too.
    """
    d = b - a
    shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
    g = (np.sqrt(5.0) - 1.0) / 2.0

    def f(t):
        return box_signed_distance(a + t[..., None] * d, lo, hi)

    t0, t1 = np.zeros(shape), np.ones(shape)
    x1, x2 = t1 - g * (t1 - t0), t0 + g * (t1 - t0)
    f1, f2 = f(x1), f(x2)
    for _ in range(iterations):
        left = f1 <= f2                        # the minimum lies in [t0, x2]
        t1 = np.where(left, x2, t1)
        t0 = np.where(left, t0, x1)
        new = np.where(left, t1 - g * (t1 - t0), t0 + g * (t1 - t0))
        fn = f(new)
        x2, f2, x1, f1 = (np.where(left, x1, new), np.where(left, f1, fn),
                          np.where(left, new, x2), np.where(left, fn, f2))
    best = np.minimum(np.minimum(f1, f2), f((t0 + t1) / 2.0))
    return np.minimum(best, np.minimum(box_signed_distance(a, lo, hi), box_signed_distance(b, lo, hi)))


def segment_segment_distance(p1, q1, p2, q2, eps=1e-12):
    r"""Distance [mm] between segments [p1, q1] and [p2, q2] (broadcast over leading axes).

    .. math:: \min_{s, t \in [0, 1]} \|p_1 + s\,d_1 - p_2 - t\,d_2\|

    by the closest points of the two lines clamped to the segments (Ericson,
    *Real-Time Collision Detection*, 5.1.9), degenerate segments included.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    a_ok, e_ok = a > eps, e > eps
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0),
                                                                0.0, 1.0), 0.0)
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # Degenerate cases: a point against a segment, or two points.
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / safe_a, 0.0, 1.0), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / safe_e, 0.0, 1.0), t))
    gap = p1 + s[..., None] * d1 - p2 - t[..., None] * d2
    return np.linalg.norm(gap, axis=-1)


@dataclass(frozen=True, eq=False)
class Feasibility:
    """What a pose must satisfy for the cell to run it, and what the tracker sees from it.

    Attributes
    ----------
    robot : model.Robot
    joint_limits : array, shape (n_joints, 2), [deg or mm]
        The robot's limits shrunk by the joint margin.
    workcell : (array (3,), array (3,)) or None, [mm]
        The robot's work-cell box shrunk by the work-cell margin.
    keep_out : tuple of (array (3,), array (3,)), [mm]
    link_radius : float, [mm]
    trackers : array, shape (n_stations, 3), [mm]
        Tracker placements in the robot base frame (none: every point visible).
    joint_margin : float, [deg or mm]
    workcell_margin : float, [mm]
    """

    robot: object
    joint_limits: np.ndarray
    workcell: tuple | None
    keep_out: tuple
    link_radius: float
    trackers: np.ndarray
    joint_margin: float = DEFAULT_JOINT_MARGIN
    workcell_margin: float = 0.0
    _cos_acceptance: float = field(default=1.0, repr=False)
    #: station ids of the trackers when not S1, S2, ... (a design using some placements only)
    station_labels: tuple = ()

    @classmethod
    def build(cls, robot, *, joint_margin=DEFAULT_JOINT_MARGIN, workcell_margin=0.0, trackers=()):
        """The feasibility of ``robot``'s file (keep-out, radius, normals, acceptance) with the margins
        [deg or mm; mm] and tracker placements (n_stations, 3) [mm, base frame] of the command line."""
        joint_margin, workcell_margin = float(joint_margin), float(workcell_margin)
        if not (np.isfinite(joint_margin) and joint_margin >= 0):
            raise UserError(f"--joint-margin {joint_margin:g}: expected a margin >= 0 (deg or mm)")
        if not (np.isfinite(workcell_margin) and workcell_margin >= 0):
            raise UserError(f"--workcell-margin {workcell_margin:g}: expected a margin >= 0 in mm")
        lim = robot.joint_limits.copy()
        lim[:, 0] += joint_margin
        lim[:, 1] -= joint_margin
        for k in np.flatnonzero(lim[:, 0] > lim[:, 1]):
            raise UserError(f"--joint-margin {joint_margin:g}: joint {k + 1} of robot {robot.name} has limits "
                            f"[{robot.joint_limits[k, 0]:g}, {robot.joint_limits[k, 1]:g}], narrower than twice "
                            "the margin")
        box = None
        if robot.workcell is not None:
            box = (robot.workcell[0] + workcell_margin, robot.workcell[1] - workcell_margin)
            if np.any(box[0] >= box[1]):
                raise UserError(f"--workcell-margin {workcell_margin:g}: leaves nothing of the work-cell box of "
                                f"robot {robot.name}")
        trackers = np.asarray(trackers, dtype=float).reshape(-1, 3)
        if trackers.shape[0] and robot.normals is None:
            raise UserError(f"--tracker: robot {robot.name} has no tool 'normals' (one unit vector in F per "
                            "reference point) in its robot file; add them to use tracker visibility")
        return cls(robot, lim, box, tuple(robot.keep_out), float(robot.link_radius), trackers,
                   joint_margin, workcell_margin, float(np.cos(np.radians(robot.acceptance_deg))))

    @property
    def station_ids(self):
        """``S1, S2, ...`` in tracker order (``("S1",)`` without trackers)."""
        if self.station_labels:
            return tuple(self.station_labels)
        return tuple(f"S{s}" for s in range(1, max(1, self.trackers.shape[0]) + 1))

    @property
    def has_trackers(self):
        return self.trackers.shape[0] > 0

    # ------------------------------------------------------------- geometry
    def geometry(self, q):
        """(flange rotation (K, 3, 3), joint and flange origins (K, n_joints + 1, 3) [mm], reference
        points (K, n_points, 3) [mm]) from one evaluation of the chain (:meth:`model.Robot.skeleton`);
        the ``geometry`` argument of the methods below, to share it."""
        return self.robot.skeleton(q)

    def links(self, q, geometry=None):
        """Link segments: (start, end) arrays of shape (K, n_links, 3) [mm], joint 2 -> 3 -> ... -> flange."""
        o = (geometry or self.geometry(q))[1]
        return o[:, 1:-1], o[:, 2:]

    def sight_links(self, q, geometry=None):
        """The links that can block the line of sight: those before the last two joints,
        (start, end) of shape (K, n, 3) [mm] (n may be 0)."""
        o = (geometry or self.geometry(q))[1]
        n = self.robot.n_joints
        return o[:, 1:n - 2], o[:, 2:n - 1]

    # ---------------------------------------------------------- constraints
    def within_limits(self, q, tolerance=1e-9):
        """bool (K,): every joint within the limits less the margin."""
        q = self.robot.check_joints(q)
        lim = self.joint_limits
        return np.all((q >= lim[:, 0] - tolerance) & (q <= lim[:, 1] + tolerance), axis=1)

    def clearances(self, q, geometry=None):
        r"""Every geometric constraint of each pose as a value that is >= 0 when it holds, [mm].

        Columns: the work-cell box less its margin (:math:`p - p^{\min}`, :math:`p^{\max} - p`
        per point and axis), the signed distance of each point to each keep-out box, and
        the signed distance of each link to each box less the link radius.

        Returns
        -------
        array, shape (K, n_constraints), [mm]
        """
        q = self.robot.check_joints(q)
        K = q.shape[0]
        geometry = geometry or self.geometry(q)
        p = geometry[2]                                                    # (K, n_pts, 3)
        parts = []
        if self.workcell is not None:
            lo, hi = self.workcell
            parts += [(p - lo).reshape(K, -1), (hi - p).reshape(K, -1)]
        if self.keep_out:
            a, b = self.links(q, geometry)
            for lo, hi in self.keep_out:
                parts.append(box_signed_distance(p, lo, hi))
                parts.append(segment_box_distance(a, b, lo, hi) - self.link_radius)
        return np.concatenate(parts, axis=1) if parts else np.zeros((K, 0))

    def feasible(self, q, geometry=None):
        """bool (K,): within the margins, the work cell, and clear of every keep-out box (links included)."""
        q = self.robot.check_joints(q)
        ok = self.within_limits(q)
        c = self.clearances(q, geometry)
        if c.shape[1]:
            ok &= np.all(c >= -1e-9, axis=1)
        return ok

    def violation(self, q):
        """What the first unmet constraint of one pose is (a phrase), or None when it is feasible."""
        q = self.robot.check_joints(q)[:1]
        lim = self.joint_limits
        for k in range(q.shape[1]):
            if not lim[k, 0] - 1e-9 <= q[0, k] <= lim[k, 1] + 1e-9:
                return (f"q{k + 1} = {q[0, k]:g} is within {self.joint_margin:g} of its limits "
                        f"[{self.robot.joint_limits[k, 0]:g}, {self.robot.joint_limits[k, 1]:g}] (--joint-margin)")
        p = self.robot.positions(q)[0]
        if self.workcell is not None:
            lo, hi = self.workcell
            if np.any(p < lo - 1e-9) or np.any(p > hi + 1e-9):
                return (f"a reference point lies outside the work-cell box less the {self.workcell_margin:g} mm "
                        "margin")
        a, b = self.links(q)
        for i, (lo, hi) in enumerate(self.keep_out):
            if np.any(box_signed_distance(p, lo, hi) < -1e-9):
                return f"a reference point lies inside keep_out[{i}]"
            d = segment_box_distance(a[0], b[0], lo, hi)
            if np.any(d < self.link_radius - 1e-9):
                link = int(np.argmin(d)) + 2
                return (f"the link from joint {link} comes within {max(d.min(), 0):.1f} mm of keep_out[{i}] "
                        f"(link_radius {self.link_radius:g} mm)")
        return None

    # ----------------------------------------------------------- visibility
    def incidence_margin(self, q, station, geometry=None):
        r""":math:`\hat n_j \cdot (c_s - p_j)/\|c_s - p_j\| - \cos\alpha` per pose and point: (K, n_points).

        station : array of int, shape (K,), index into :attr:`trackers`.
        """
        R, _, p = geometry or self.geometry(q)
        n = np.einsum("kab,jb->kja", R, self.robot.normals)
        c = self.trackers[np.asarray(station, dtype=int)][:, None, :]
        d = c - p
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return np.sum(n * d, axis=-1) - self._cos_acceptance

    def sight_clearance(self, q, station, geometry=None):
        """Distance of each line of sight from the blocking links less the link radius, [mm]: (K, n_points);
        +inf when no link can block it."""
        geometry = geometry or self.geometry(q)
        p = geometry[2]                                                     # (K, n_pts, 3)
        c = self.trackers[np.asarray(station, dtype=int)][:, None, :]       # (K, 1, 3)
        a, b = self.sight_links(q, geometry)                                        # (K, n_l, 3)
        if a.shape[1] == 0:
            return np.full(p.shape[:2], np.inf)
        d = segment_segment_distance(p[:, :, None, :], np.broadcast_to(c, p.shape)[:, :, None, :],
                                     a[:, None, :, :], b[:, None, :, :])
        return d.min(axis=2) - self.link_radius

    def visible(self, q, station, geometry=None):
        """bool (K, n_points): point j of pose k seen from tracker ``station[k]`` (all True without trackers)."""
        q = self.robot.check_joints(q)
        if not self.has_trackers:
            return np.ones((q.shape[0], self.robot.n_points), dtype=bool)
        geometry = geometry or self.geometry(q)
        return ((self.incidence_margin(q, station, geometry) >= 0.0)
                & (self.sight_clearance(q, station, geometry) >= 0.0))

    def admissible(self, q):
        """bool (K,): feasible and, with trackers, some point visible from some tracker."""
        q = self.robot.check_joints(q)
        geometry = self.geometry(q)
        ok = self.feasible(q, geometry)
        if self.has_trackers and np.any(ok):
            idx = np.flatnonzero(ok)
            sub = tuple(g[idx] for g in geometry)
            seen = np.zeros(idx.size, dtype=bool)
            for s in range(self.trackers.shape[0]):
                seen |= self.visible(q[idx], np.full(idx.size, s), sub).any(axis=1)
            ok[idx] = seen
        return ok

    def expand(self, q):
        """(pose, station) candidates with at least one visible point.

        Returns
        -------
        q : array, shape (K', n_joints); station : int array (K',); visible : bool array (K', n_points)
        """
        q = self.robot.check_joints(q)
        K = q.shape[0]
        if not self.has_trackers:
            return q, np.zeros(K, dtype=int), np.ones((K, self.robot.n_points), dtype=bool)
        S = self.trackers.shape[0]
        qq = np.tile(q, (S, 1))
        st = np.repeat(np.arange(S), K)
        vis = self.visible(qq, st, tuple(np.tile(g, (S,) + (1,) * (g.ndim - 1)) for g in self.geometry(q)))
        keep = vis.any(axis=1)
        return qq[keep], st[keep], vis[keep]
