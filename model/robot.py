"""The :class:`Robot`: a serial chain with named calibration parameters.

Positions of flange-frame points, the flange pose and the analytic
Jacobians with respect to the parameters and the joints, all vectorized over
K configurations. Units at this boundary: mm and deg.
"""

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .errors import UnknownParameterError, UserError
from .kinematics import DEG, chain_frames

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
    nongeometric : NonGeometricModel or None
        Gravity compliance and harmonic joint terms (:mod:`model.nongeometric`);
        their coefficients follow the geometric parameters in model order.
    imported : dict or None
        Where an imported robot came from (``python -m model import``):
        ``format`` (``"urdf"`` or ``"dh"``), ``file``, and for a URDF ``base``
        and ``flange`` link names; None for a hand-written file.
    reduced_for_points : int or None
        Number of tool points for which the parameter set was reduced (the
        irreducible set depends on it); the file's ``tool_points`` must have as many.
    plausible : dict or None
        The robot file's ``plausible`` table: largest deviations a manufactured
        robot of this model shows (``length_mm``, ``angle_deg``,
        ``joint_offset_deg``); None: the defaults of :mod:`identify.plausibility`.
    keep_out : tuple of (array (3,), array (3,))
        Boxes [mm] in the robot base frame that no reference point and no link may enter.
    link_radius : float, [mm]
        Radius of the capsules around the links (:mod:`doe.feasibility`).
    normals : array, shape (n_points, 3), or None
        Unit axis of each reference point's reflector in F (visibility); None: not given.
    acceptance_deg : float, [deg]
        Largest angle between a reflector's axis and the direction to the tracker.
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
    nongeometric: object = None
    imported: dict | None = None
    reduced_for_points: int | None = None
    plausible: dict | None = None
    keep_out: tuple = ()
    link_radius: float = 50.0
    normals: np.ndarray | None = None
    acceptance_deg: float = 30.0
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    #: Configurations evaluated together: enough to amortise Python's overhead,
    #: few enough for the working arrays to stay in cache.
    chunk_size: ClassVar[int] = 4096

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
        set_(self, "keep_out", tuple((np.array(lo, float), np.array(hi, float)) for lo, hi in self.keep_out))
        if self.normals is not None:
            n = np.array(self.normals, dtype=float).reshape(-1, 3)
            set_(self, "normals", n / np.linalg.norm(n, axis=1, keepdims=True))
        joint_elements = sorted((e.joint, i) for i, e in enumerate(self.chain) if e.joint is not None)
        param_elements = [i for i, e in enumerate(self.chain) if e.param is not None]
        c = self._cache
        c["joint_elements"] = [i for _, i in joint_elements]
        c["param_elements"] = param_elements
        c["kinds"] = [e.kind for e in self.chain]
        c["axes"] = [e.axis for e in self.chain]
        c["base_values"] = np.array([e.value for e in self.chain])
        names = [self.chain[i].param for i in param_elements]
        ng = self.nongeometric
        if ng is not None and ng.n_terms == 0:
            ng = None
            set_(self, "nongeometric", None)
        if ng is not None:
            names += list(ng.term_names)
            # Jacobian elements: the parameters' and, after them, the joints carrying terms.
            extra = sorted({c["joint_elements"][j - 1] for j in ng.term_joints} - set(param_elements))
            c["jacobian_elements"] = param_elements + extra
            c["term_columns"] = [c["jacobian_elements"].index(c["joint_elements"][j - 1])
                                 for j in ng.term_joints]
        c["names"] = tuple(names)
        c["n_geometric"] = len(param_elements)
        c["index"] = {n: k for k, n in enumerate(names)}

    # ----------------------------------------------------------------- names
    @property
    def n_joints(self):
        return len(self._cache["joint_elements"])

    @property
    def n_points(self):
        return self.tool_points.shape[0]

    @property
    def parameter_names(self):
        """Calibration parameters in model order (SPEC's order for built-ins), the
        non-geometric coefficients last."""
        return self._cache["names"]

    @property
    def geometric_parameter_names(self):
        """The chain's parameters (model order), without the non-geometric coefficients."""
        return self._cache["names"][:self._cache["n_geometric"]]

    @property
    def nongeometric_parameter_names(self):
        """The non-geometric coefficients (``cJ``, ``hsJ_K``, ``hcJ_K``), model order."""
        return self._cache["names"][self._cache["n_geometric"]:]

    @property
    def parameter_units(self):
        """``"mm"`` or ``"deg"`` per parameter (``"deg/kN·m"`` for compliances), in model order."""
        units = tuple(self.chain[i].unit for i in self._cache["param_elements"])
        return units if self.nongeometric is None else units + self.nongeometric.term_units

    @property
    def nominal(self):
        """Nominal value [mm or deg] per parameter, in model order."""
        values = np.array([self.chain[i].value for i in self._cache["param_elements"]])
        return values if self.nongeometric is None else np.concatenate([values, self.nongeometric.nominal])

    @property
    def parameter_bounds(self):
        """Mapping name -> (lo, hi) on the deviation, for parameters that have bounds."""
        out = {self.chain[i].param: self.chain[i].bounds
               for i in self._cache["param_elements"] if self.chain[i].bounds is not None}
        if self.nongeometric is not None:
            out.update(self.nongeometric.bounds)
        return out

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
        n = len(self._cache["names"])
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
            chain[i] = dataclasses.replace(e, value=e.value + d[k])
        ng = self.nongeometric
        if ng is not None:   # the torques keep their nominal geometry (model.nongeometric)
            ng = ng.with_values(ng.nominal + d[self._cache["n_geometric"]:])
        return self.replace(chain=tuple(chain), nongeometric=ng)

    def calibrated(self, deviations, tool_points):
        """The robot as calibrated: nominal plus ``deviations``, the reference points at
        ``tool_points`` (n_points, 3) [mm in F], and the TCP moved with them (SPEC, The TCP:
        the least-squares rigid motion from the nominal points to these)."""
        from .tool import moved_tcp

        return self.with_deviations(deviations).replace(
            tool_points=tool_points, tcp=moved_tcp(self.tool_points, self.tcp, tool_points))

    def replace(self, **changes):
        """A copy with some attributes changed (``tool_points``, ``known``, ...)."""
        fields = dict(name=self.name, description=self.description, chain=self.chain,
                      tool_points=self.tool_points, tcp=self.tcp, test_pose=self.test_pose,
                      workcell=self.workcell, known=self.known, source=self.source,
                      nongeometric=self.nongeometric)
        fields.update(imported=self.imported, reduced_for_points=self.reduced_for_points,
                      plausible=self.plausible)
        fields.update(keep_out=self.keep_out, link_radius=self.link_radius, normals=self.normals,
                      acceptance_deg=self.acceptance_deg)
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

    def _chunks(self, K):
        step = max(int(self.chunk_size), 1)
        return [slice(a, min(a + step, K)) for a in range(0, K, step)]

    def _element_values(self, q, d):
        """Per chain element a float or an array (K,): value + direction * q_k + deviation [mm or deg]."""
        c = self._cache
        values = [float(v) for v in c["base_values"]]
        for k, e in enumerate(c["param_elements"]):
            values[e] += float(d[k])
        for k, e in enumerate(c["joint_elements"]):
            values[e] = values[e] + self.chain[e].direction * q[:, k]
        if self.nongeometric is not None:
            n = self.nongeometric.joint_offsets(q, self._coefficients(d))
            for k in sorted(set(self.nongeometric.term_joints)):
                e = c["joint_elements"][k - 1]
                values[e] = values[e] + n[:, k - 1]
        return values

    def _coefficients(self, d):
        """Non-geometric coefficients: nominal plus their deviations in ``d``."""
        return self.nongeometric.nominal + d[self._cache["n_geometric"]:]

    def _frames(self, q, d, record=()):
        c = self._cache
        return chain_frames(c["kinds"], c["axes"], self._element_values(q, d), q.shape[0], record)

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
        d = self.deviation_vector(deviations)
        K = q.shape[0]
        R = np.empty((K, 3, 3))
        o = np.empty((K, 3))
        for part in self._chunks(K):
            F, p, _, _ = self._frames(q[part], d)
            R[part] = F.transpose(2, 1, 0)
            o[part] = p.T
        return R, o

    def joint_origins(self, q, deviations=None):
        """Origin of each joint's frame (on its axis) in the robot base frame: the robot's skeleton.

        Parameters
        ----------
        q : array, shape (K, n_joints), [deg or mm]
        deviations : mapping name -> [mm or deg], optional

        Returns
        -------
        array, shape (K, n_joints, 3), [mm]
            Joint 1 first; the frame just before the joint's element of the chain.
        """
        q = self.check_joints(q)
        d = self.deviation_vector(deviations)
        elements = self._cache["joint_elements"]
        out = np.empty((q.shape[0], len(elements), 3))
        for part in self._chunks(q.shape[0]):
            _, _, _, origins = self._frames(q[part], d, elements)
            out[part] = origins.transpose(1, 2, 0)
        return out

    def skeleton(self, q, points=None):
        """Flange pose, joint origins and flange-frame points from one evaluation of the chain.

        Returns
        -------
        rotation : array, shape (K, 3, 3)          ``flange_to_base``
        origins : array, shape (K, n_joints + 1, 3), [mm]   joints 1..n, then the flange origin
        positions : array, shape (K, n_points, 3), [mm]     the points (default the tool points)
        """
        q = self.check_joints(q)
        d = self.deviation_vector(None)
        u = self._points(points)
        elements = self._cache["joint_elements"]
        K = q.shape[0]
        R = np.empty((K, 3, 3))
        o = np.empty((K, len(elements) + 1, 3))
        pos = np.empty((K, u.shape[0], 3))
        for part in self._chunks(K):
            F, p, _, origins = self._frames(q[part], d, elements)
            R[part] = F.transpose(2, 1, 0)
            o[part, :-1] = origins.transpose(1, 2, 0)
            o[part, -1] = p.T
            for j, (ux, uy, uz) in enumerate(u):
                pos[part, j] = (p + F[0] * ux + F[1] * uy + F[2] * uz).T
        return R, o, pos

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
        q = self.check_joints(q)
        d = self.deviation_vector(deviations)
        u = self._points(points)
        out = np.empty((q.shape[0], u.shape[0], 3))
        for part in self._chunks(q.shape[0]):
            F, p, _, _ = self._frames(q[part], d)
            for j, (ux, uy, uz) in enumerate(u):
                out[part, j] = (p + F[0] * ux + F[1] * uy + F[2] * uz).T
        return out

    def _twists(self, q, d, elements, scale):
        """Flange twist per unit of each element's value, component first.

        Returns F (3, 3, K), omega (3, K, n) [rad per unit] and v (3, K, n)
        [mm per unit], v being the velocity of the flange origin.
        """
        F, p, axis, origin = self._frames(q, d, elements)
        kinds = self._cache["kinds"]
        rotation = np.array([kinds[e] == "R" for e in elements], dtype=float)
        omega = axis * (scale * rotation * DEG)
        lever = p[:, :, None] - origin
        v = np.empty_like(omega)
        v[0] = omega[1] * lever[2] - omega[2] * lever[1]
        v[1] = omega[2] * lever[0] - omega[0] * lever[2]
        v[2] = omega[0] * lever[1] - omega[1] * lever[0]
        v += axis * (scale * (1.0 - rotation))
        return F, omega, v

    def _point_jacobian(self, q, deviations, elements, scale, points):
        # v_p = v_F + omega x (p - p_F), with p - p_F = R_F u.
        q = self.check_joints(q)
        d = self.deviation_vector(deviations)
        u = self._points(points)
        scale = np.asarray(scale, dtype=float)
        out = np.empty((q.shape[0], u.shape[0], 3, len(elements)))
        for part in self._chunks(q.shape[0]):
            F, w, v = self._twists(q[part], d, elements, scale)
            for j, (ux, uy, uz) in enumerate(u):
                r = F[0] * ux + F[1] * uy + F[2] * uz          # (3, Kc) [mm]
                block = out[part, j]                              # (Kc, 3, n)
                for c0, c1, c2 in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
                    np.multiply(w[c1], r[c2][:, None], out=block[:, c0])
                    block[:, c0] -= w[c2] * r[c1][:, None]
                    block[:, c0] += v[c0]
        return out

    def parameter_jacobian(self, q, deviations=None, points=None):
        r"""Identification Jacobian :math:`\partial p_{kj} / \partial \pi`.

        Returns
        -------
        array, shape (K, n_points, 3, n_params), [mm/mm or mm/deg]
        """
        c = self._cache
        if self.nongeometric is None:
            elements = c["param_elements"]
            return self._point_jacobian(q, deviations, elements, np.ones(len(elements)), points)
        # d p / d a_t = B_t(q) * (d p / d value of joint j_t's element).
        q = self.check_joints(q)
        elements = c["jacobian_elements"]
        J = self._point_jacobian(q, deviations, elements, np.ones(len(elements)), points)
        B = self.nongeometric.basis(q)
        terms = J[..., c["term_columns"]] * B[:, None, None, :]
        return np.concatenate([J[..., :c["n_geometric"]], terms], axis=-1)

    def joint_jacobian(self, q, deviations=None, points=None):
        r"""Joint Jacobian :math:`\partial p_{kj} / \partial q` in the controller's convention.

        Returns
        -------
        array, shape (K, n_points, 3, n_joints), [mm/deg or mm/mm]
        """
        elements = self._cache["joint_elements"]
        if self.nongeometric is not None:
            q = self.check_joints(q)
            J = self._point_jacobian(q, deviations, elements, np.ones(len(elements)), points)
            return J @ self._joint_value_jacobian(q, deviations)[:, None]
        scale = np.array([self.chain[e].direction for e in elements])
        return self._point_jacobian(q, deviations, elements, scale, points)

    def _joint_value_jacobian(self, q, deviations):
        """d (joint element value) / d q: array (K, n_joints, n_joints) (with non-geometric terms)."""
        d = self.deviation_vector(deviations)
        return self.nongeometric.joint_value_jacobian(q, self._coefficients(d))

    def flange_joint_jacobian(self, q, deviations=None):
        r"""Flange twist per joint unit: rows (v_F [mm], omega [rad]) per deg (or mm).

        Returns
        -------
        array, shape (K, 6, n_joints)
        """
        q = self.check_joints(q)
        d = self.deviation_vector(deviations)
        elements = self._cache["joint_elements"]
        if self.nongeometric is None:
            scale = np.array([self.chain[e].direction for e in elements])
        else:
            scale = np.ones(len(elements))
        out = np.empty((q.shape[0], 6, len(elements)))
        for part in self._chunks(q.shape[0]):
            _, w, v = self._twists(q[part], d, elements, scale)
            out[part, :3] = v.transpose(1, 0, 2)
            out[part, 3:] = w.transpose(1, 0, 2)
        if self.nongeometric is not None:
            out = out @ self._joint_value_jacobian(q, d)
        return out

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
