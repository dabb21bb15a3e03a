"""The :class:`Robot`: a serial chain with named calibration parameters.

Positions of flange-frame points, the flange pose and the analytic
Jacobians with respect to the parameters and the joints, all vectorized over
K configurations. Units at this boundary: mm and deg.
"""

from dataclasses import dataclass, field

import numpy as np

from .chain import ChainElement
from .errors import UnknownParameterError, UserError
from .kinematics import DEG, evaluate_chain

__all__ = ["Robot"]


@dataclass(frozen=True, eq=False)
class Robot:
    """A robot model as described by a SPEC robot file.

    Attributes
    ----------
    name, description : str
    chain : tuple of ChainElement
        From the robot base frame to the flange frame F.
    tool_points : array, shape (n_points, 3), [mm]
        Nominal reference points in F.
    tcp : array, shape (3,), [mm]
        Nominal TCP in F, rigidly attached to the reference points.
    test_pose : array, shape (n_joints,), [deg or mm], or None
    workcell : (array (3,), array (3,)) or None
        Box [mm] in the robot base frame in which every reference point must lie.
    known : tuple of str
        Groups treated as known by default: ``"base"``, ``"tool"``.
    """

    name: str
    description: str
    chain: tuple
    tool_points: np.ndarray
    tcp: np.ndarray
    test_pose: np.ndarray | None = None
    workcell: tuple | None = None
    known: tuple = ()
    source: str = "<robot>"
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "chain", tuple(self.chain))
        set_(self, "tool_points", np.array(self.tool_points, dtype=float).reshape(-1, 3))
        set_(self, "tcp", np.array(self.tcp, dtype=float).reshape(3))
        if self.test_pose is not None:
            set_(self, "test_pose", np.array(self.test_pose, dtype=float))
        if self.workcell is not None:
            set_(self, "workcell", (np.array(self.workcell[0], float), np.array(self.workcell[1], float)))
        set_(self, "known", tuple(self.known))
        joint_elements = sorted((e.joint, i) for i, e in enumerate(self.chain) if e.joint is not None)
        param_elements = [i for i, e in enumerate(self.chain) if e.param is not None]
        c = self._cache
        c["joint_elements"] = [i for _, i in joint_elements]
        c["param_elements"] = param_elements
        c["kinds"] = [e.kind for e in self.chain]
        c["axes"] = [e.axis for e in self.chain]
        c["base_values"] = np.array([e.value for e in self.chain])
        c["index"] = {self.chain[i].param: k for k, i in enumerate(param_elements)}
        # Each element's value: base_values + q @ joint_map + deviations @ param_map.
        joint_map = np.zeros((len(joint_elements), len(self.chain)))
        for k, i in enumerate(c["joint_elements"]):
            joint_map[k, i] = self.chain[i].direction
        param_map = np.zeros((len(param_elements), len(self.chain)))
        for k, i in enumerate(param_elements):
            param_map[k, i] = 1.0
        c["joint_map"] = joint_map
        c["param_map"] = param_map

    # ----------------------------------------------------------------- names
    @property
    def n_joints(self):
        return len(self._cache["joint_elements"])

    @property
    def n_points(self):
        return self.tool_points.shape[0]

    @property
    def parameter_names(self):
        """Calibration parameters in model order (SPEC's order for built-ins)."""
        return tuple(self.chain[i].param for i in self._cache["param_elements"])

    @property
    def parameter_units(self):
        """``"mm"`` or ``"deg"`` per parameter, in model order."""
        return tuple(self.chain[i].unit for i in self._cache["param_elements"])

    @property
    def nominal(self):
        """Nominal value [mm or deg] per parameter, in model order."""
        return np.array([self.chain[i].value for i in self._cache["param_elements"]])

    @property
    def parameter_bounds(self):
        """Mapping name -> (lo, hi) on the deviation, for parameters that have bounds."""
        return {self.chain[i].param: self.chain[i].bounds
                for i in self._cache["param_elements"] if self.chain[i].bounds is not None}

    @property
    def joint_elements(self):
        """The chain element of each joint, joint 1 first."""
        return tuple(self.chain[i] for i in self._cache["joint_elements"])

    @property
    def joint_limits(self):
        """array, shape (n_joints, 2), [deg or mm]: lower and upper limit of each joint."""
        return np.array([e.limits for e in self.joint_elements], dtype=float)

    @property
    def joint_types(self):
        """``"revolute"`` or ``"prismatic"`` per joint."""
        return tuple("revolute" if e.kind == "R" else "prismatic" for e in self.joint_elements)

    def parameter_index(self, name):
        """Position of parameter ``name`` in :attr:`parameter_names`."""
        try:
            return self._cache["index"][name]
        except KeyError:
            raise UnknownParameterError(name, self.parameter_names) from None

    def deviation_vector(self, deviations=None):
        """Deviations as an array in model order.

        deviations : mapping name -> value [mm or deg], array of shape (n_params,), or None.
        """
        n = len(self._cache["param_elements"])
        if deviations is None:
            return np.zeros(n)
        if isinstance(deviations, dict):
            out = np.zeros(n)
            for name, value in deviations.items():
                out[self.parameter_index(name)] = float(value)
            return out
        out = np.asarray(deviations, dtype=float)
        if out.shape != (n,):
            raise ValueError(f"deviations: expected shape ({n},), got {out.shape}")
        return out

    def with_deviations(self, deviations):
        """A new robot whose nominal values include ``deviations`` (the identified robot)."""
        d = self.deviation_vector(deviations)
        chain = list(self.chain)
        for k, i in enumerate(self._cache["param_elements"]):
            e = chain[i]
            chain[i] = ChainElement(e.transform, e.value + d[k], e.joint, e.direction,
                                    e.limits, e.param, e.bounds)
        return Robot(self.name, self.description, tuple(chain), self.tool_points, self.tcp,
                     self.test_pose, self.workcell, self.known, self.source)

    def replace(self, **changes):
        """A copy with some attributes changed (``tool_points``, ``known``, ...)."""
        fields = dict(name=self.name, description=self.description, chain=self.chain,
                      tool_points=self.tool_points, tcp=self.tcp, test_pose=self.test_pose,
                      workcell=self.workcell, known=self.known, source=self.source)
        fields.update(changes)
        return Robot(**fields)

    # ------------------------------------------------------------ kinematics
    def check_joints(self, q):
        """Coerce ``q`` to shape (K, n_joints) [deg or mm]; a single pose gives K = 1."""
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise UserError(f"joint values: expected shape (K, {self.n_joints}), got {q.shape}")
        return q

    def _values(self, q, deviations):
        c = self._cache
        return c["base_values"] + q @ c["joint_map"] + self.deviation_vector(deviations) @ c["param_map"]

    def _points(self, points):
        if points is None:
            return self.tool_points
        points = np.asarray(points, dtype=float)
        return points.reshape(-1, 3)

    def flange_pose(self, q, deviations=None):
        """Flange pose ``flange_to_base`` for K configurations.

        Returns
        -------
        rotation : array, shape (K, 3, 3)
        origin : array, shape (K, 3), [mm]
        """
        q = self.check_joints(q)
        ev = evaluate_chain(self._cache["kinds"], self._cache["axes"], self._values(q, deviations))
        return ev.flange_rotation, ev.flange_origin

    def positions(self, q, deviations=None, points=None):
        r"""Positions of flange-frame points in the robot base frame.

        .. math:: p_{kj} = p_F(q_k) + R_F(q_k)\, u_j

        Parameters
        ----------
        q : array, shape (K, n_joints), [deg or mm]
        deviations : mapping name -> [mm or deg], optional
        points : array, shape (n_points, 3), [mm] in F; default the tool points.

        Returns
        -------
        array, shape (K, n_points, 3), [mm]
        """
        R, o = self.flange_pose(q, deviations)
        u = self._points(points)
        return o[:, None, :] + np.einsum("kab,nb->kna", R, u)

    def _twists(self, q, deviations, elements, scale):
        """Flange twists per unit of each element's value, in the base frame.

        Returns omega (K, 3, n) [rad per unit] and v (K, 3, n) [mm per unit],
        v being the velocity of the flange origin.
        """
        c = self._cache
        ev = evaluate_chain(c["kinds"], c["axes"], self._values(q, deviations), record=elements)
        K, n = q.shape[0], len(elements)
        omega = np.zeros((K, 3, n))
        v = np.zeros((K, 3, n))
        for col, e in enumerate(elements):
            axis = ev.axes[:, col]
            if c["kinds"][e] == "T":
                v[:, :, col] = axis * scale[col]
            else:
                w = axis * (DEG * scale[col])
                omega[:, :, col] = w
                v[:, :, col] = np.cross(w, ev.flange_origin - ev.origins[:, col])
        return ev, omega, v

    @staticmethod
    def _point_columns(ev, omega, v, u):
        # v_p = v_F + omega x (p - p_F), with p - p_F = R_F u.
        r = np.einsum("kab,nb->kna", ev.flange_rotation, u)  # (K, n_points, 3)
        w = omega[:, None]                                     # (K, 1, 3, n)
        rr = r[:, :, :, None]                                  # (K, n_points, 3, 1)
        cross = np.empty(np.broadcast_shapes(w.shape, rr.shape))
        cross[:, :, 0] = w[:, :, 1] * rr[:, :, 2] - w[:, :, 2] * rr[:, :, 1]
        cross[:, :, 1] = w[:, :, 2] * rr[:, :, 0] - w[:, :, 0] * rr[:, :, 2]
        cross[:, :, 2] = w[:, :, 0] * rr[:, :, 1] - w[:, :, 1] * rr[:, :, 0]
        cross += v[:, None]
        return cross

    def parameter_jacobian(self, q, deviations=None, points=None):
        r"""Identification Jacobian :math:`\partial p_{kj} / \partial \pi`.

        Returns
        -------
        array, shape (K, n_points, 3, n_params), [mm/mm or mm/deg]
        """
        q = self.check_joints(q)
        elements = self._cache["param_elements"]
        ev, omega, v = self._twists(q, deviations, elements, np.ones(len(elements)))
        return self._point_columns(ev, omega, v, self._points(points))

    def joint_jacobian(self, q, deviations=None, points=None):
        r"""Joint Jacobian :math:`\partial p_{kj} / \partial q` in the controller's convention.

        Returns
        -------
        array, shape (K, n_points, 3, n_joints), [mm/deg or mm/mm]
        """
        q = self.check_joints(q)
        elements = self._cache["joint_elements"]
        scale = np.array([self.chain[e].direction for e in elements])
        ev, omega, v = self._twists(q, deviations, elements, scale)
        return self._point_columns(ev, omega, v, self._points(points))

    def flange_joint_jacobian(self, q, deviations=None):
        r"""Flange twist per joint unit: rows (v_F [mm], omega [rad]) per deg (or mm).

        Returns
        -------
        array, shape (K, 6, n_joints)
        """
        q = self.check_joints(q)
        elements = self._cache["joint_elements"]
        scale = np.array([self.chain[e].direction for e in elements])
        _, omega, v = self._twists(q, deviations, elements, scale)
        return np.concatenate([v, omega], axis=1)

    def tool_point_jacobian(self, q, deviations=None):
        r""":math:`\partial p_{kj} / \partial u_j = R_F(q_k)`: array, shape (K, 3, 3), [mm/mm]."""
        R, _ = self.flange_pose(q, deviations)
        return R

    def within_limits(self, q, tolerance=1e-9):
        """array of bool, shape (K,): every joint inside its limits."""
        q = self.check_joints(q)
        lim = self.joint_limits
        return np.all((q >= lim[:, 0] - tolerance) & (q <= lim[:, 1] + tolerance), axis=1)

    def within_workcell(self, q, deviations=None):
        """array of bool, shape (K,): every reference point inside the work-cell box."""
        q = self.check_joints(q)
        if self.workcell is None:
            return np.ones(q.shape[0], dtype=bool)
        p = self.positions(q, deviations)
        lo, hi = self.workcell
        return np.all((p >= lo) & (p <= hi), axis=(1, 2))
