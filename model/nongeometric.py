r"""Non-geometric joint terms: gravity compliance and harmonic joint errors.

A joint element is evaluated at ``value + direction * q_j + dq_j + n_j(q)`` with

.. math::
    n_j(q) = c_j\,\tau_j(q) + \sum_k \big(s_{jk} \sin(k q_j) + c_{jk} \cos(k q_j)\big)

- :math:`\tau_j(q)` [kN·m]: the gravity torque about joint j's axis of the
  masses moved by joint j, :math:`\tau_j = \sum_m F_m \cdot (z_j \times (r_m - o_j))`
  with :math:`F_m = m\,g_0\,\hat g` (:math:`g_0` = 9.80665 m/s², :math:`\hat g`
  the gravity direction in the robot base frame, default -z), :math:`z_j, o_j`
  the joint's axis and origin, :math:`r_m` the mass's centre. The masses are
  the file's link masses plus the payload (in F); without masses, a unit mass
  at the wrist (the origin of the last joint) gives a *lumped* coefficient.
  :math:`c_j` [deg per kN·m], name ``cJ``.
- harmonics of order k of the controller's joint value :math:`q_j` [deg],
  names ``hsJ_K``, ``hcJ_K`` [deg].

The torques are computed on the robot's nominal geometry (the reference chain
fixed when the model is built): the deviations of the geometric parameters
change them by their relative size (~1e-3), a second-order effect on the
deflection that is neglected; so every term is linear in its coefficient and
the coefficient's Jacobian is the basis function times the joint's.
"""

from dataclasses import dataclass, replace

import numpy as np

from .kinematics import DEG, chain_frames

__all__ = ["NonGeometricModel", "Mass", "G0", "default_gravity_joints", "robot_default_gravity_joints", "with_terms"]

#: standard gravity [m/s^2]
G0 = 9.80665
#: N·mm -> kN·m
_NMM_TO_KNM = 1e-6


@dataclass(frozen=True)
class Mass:
    """A point mass: ``mass`` [kg] at ``com`` [mm] in the frame after joint ``link``
    (``link = None``: in the flange frame F, the payload)."""

    link: int | None
    mass: float
    com: tuple


@dataclass(frozen=True, eq=False)
class NonGeometricModel:
    """Non-geometric terms of a robot and the nominal geometry their torques are computed on.

    Attributes
    ----------
    gravity_joints : tuple of int
        1-based joints with a compliance coefficient ``cJ``.
    harmonics : tuple of (int, int)
        ``(joint, order)`` pairs, each with ``hsJ_K`` and ``hcJ_K``.
    masses : tuple of Mass
        Link masses (empty: lumped unit mass at the wrist).
    payload : Mass or None
        Payload in F (used only with link masses).
    gravity_direction : array, shape (3,)
        Unit vector of gravity in the robot base frame.
    values : dict name -> float
        Nominal value of each coefficient [deg per kN·m or deg].
    bounds : dict name -> (lo, hi)
        Bounds on deviations.
    kinds, axes, reference_values, joint_elements, directions :
        The nominal chain (element kinds, axes, values [mm or deg]) and the
        element index and direction of each joint.
    """

    gravity_joints: tuple
    harmonics: tuple
    masses: tuple
    payload: Mass | None
    gravity_direction: np.ndarray
    values: dict
    bounds: dict
    kinds: tuple
    axes: tuple
    reference_values: tuple
    joint_elements: tuple
    directions: tuple

    @classmethod
    def for_chain(cls, chain, *, gravity_joints=(), harmonics=(), masses=(), payload=None,
                  gravity_direction=(0.0, 0.0, -1.0), values=None, bounds=None):
        """The model for ``chain`` (tuple of ChainElement), its nominal values as the reference."""
        joint_elements = [i for _, i in sorted((e.joint, i) for i, e in enumerate(chain)
                                               if e.joint is not None)]
        g = np.asarray(gravity_direction, dtype=float)
        g = g / np.linalg.norm(g)
        return cls(tuple(int(j) for j in gravity_joints),
                   tuple((int(j), int(k)) for j, k in harmonics),
                   tuple(masses), payload, g, dict(values or {}), dict(bounds or {}),
                   tuple(e.kind for e in chain), tuple(e.axis for e in chain),
                   tuple(float(e.value) for e in chain), tuple(joint_elements),
                   tuple(float(chain[i].direction) for i in joint_elements))

    # ----------------------------------------------------------------- names
    @property
    def lumped(self):
        """True when the torques are those of a unit mass at the wrist."""
        return not self.masses

    @property
    def term_names(self):
        """Coefficient names in model order: ``cJ`` of each gravity joint, then ``hsJ_K, hcJ_K``."""
        names = [f"c{j}" for j in self.gravity_joints]
        for j, k in self.harmonics:
            names += [f"hs{j}_{k}", f"hc{j}_{k}"]
        return tuple(names)

    @property
    def term_units(self):
        return tuple(["deg/kN·m"] * len(self.gravity_joints) + ["deg"] * (2 * len(self.harmonics)))

    @property
    def term_joints(self):
        """1-based joint of each term."""
        out = list(self.gravity_joints)
        for j, _ in self.harmonics:
            out += [j, j]
        return tuple(out)

    @property
    def nominal(self):
        return np.array([float(self.values.get(n, 0.0)) for n in self.term_names])

    @property
    def n_terms(self):
        return len(self.gravity_joints) + 2 * len(self.harmonics)

    def with_values(self, values):
        """A copy whose nominal coefficients are ``values`` (array in model order)."""
        return replace(self, values=dict(zip(self.term_names, (float(v) for v in values))))

    def with_payload(self, mass_kg, com_mm=(0.0, 0.0, 0.0)):
        """A copy with the payload ``mass_kg`` [kg] at ``com_mm`` [mm in F]."""
        return replace(self, payload=Mass(None, float(mass_kg), tuple(float(v) for v in com_mm)))

    # --------------------------------------------------------------- torques
    def _point_masses(self):
        """(end, mass [kg], com [mm]) per point mass: ``end`` elements of the chain place its frame."""
        n_elements = len(self.kinds)
        if self.lumped:
            return [(self.joint_elements[-1], 1.0, (0.0, 0.0, 0.0))]
        out = [(self.joint_elements[m.link - 1] + 1, m.mass, m.com) for m in self.masses]
        if self.payload is not None and self.payload.mass != 0.0:
            out.append((n_elements, self.payload.mass, self.payload.com))
        return out

    def _geometry(self, q):
        """Joint axes z, origins o (3, K, n_joints) and mass centres r (3, K, n_masses) [mm]."""
        K = q.shape[0]
        values = list(self.reference_values)
        for k, e in enumerate(self.joint_elements):
            values[e] = values[e] + self.directions[k] * q[:, k]
        masses = self._point_masses()
        _, _, z, o = chain_frames(self.kinds, self.axes, values, K, record=self.joint_elements)
        r = np.empty((3, K, len(masses)))
        frames = {}
        for i, (end, _, com) in enumerate(masses):
            if end not in frames:
                frames[end] = chain_frames(self.kinds[:end], self.axes[:end], values[:end], K)[:2]
            F, p = frames[end]
            r[:, :, i] = p + F[0] * com[0] + F[1] * com[1] + F[2] * com[2]
        return z, o, r, masses

    def _forces(self, masses):
        """Gravity force of each mass [N]: array (3, n_masses)."""
        m = np.array([mass for _, mass, _ in masses])
        return self.gravity_direction[:, None] * (G0 * m)[None, :]

    def torques(self, q):
        r"""Gravity torque about each joint's axis, :math:`\tau_j(q)` [kN·m].

        q : array, shape (K, n_joints), [deg or mm]. Returns array, shape (K, n_joints).
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        z, o, r, masses = self._geometry(q)
        F = self._forces(masses)
        moved = self._moved(masses)                                   # (n_joints, n_masses)
        lever = r[:, :, None, :] - o[:, :, :, None]                   # (3, K, nj, nm)
        w = np.cross(z[:, :, :, None], lever, axis=0)                 # z_j x (r_m - o_j)
        tau = np.einsum("ckjm,cm,jm->kj", w, F, moved)
        return tau * _NMM_TO_KNM

    def _moved(self, masses):
        """Mask (n_joints, n_masses): joint j moves mass m (its element lies before the mass's frame)."""
        ends = np.array([end for end, _, _ in masses])
        return (np.array(self.joint_elements)[:, None] < ends[None, :]).astype(float)

    def torque_derivatives(self, q):
        r""":math:`\partial \tau_j / \partial q_k` [kN·m per deg or per mm] in the controller's convention.

        For a revolute joint k (per rad of its element value):
        :math:`k \le j`: :math:`\sum_m F_m\cdot(z_k \times (z_j \times (r_m - o_j)))`;
        :math:`k > j`: :math:`\sum_{m\ \text{moved by}\ k} F_m\cdot(z_j \times (z_k \times (r_m - o_k)))`.
        A prismatic joint k: 0 before j, :math:`\sum F_m\cdot(z_j\times z_k)` after.

        Returns array, shape (K, n_joints, n_joints): [k, j, l] = d tau_j / d q_l.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        z, o, r, masses = self._geometry(q)
        F = self._forces(masses)
        moved = self._moved(masses)
        nj = len(self.joint_elements)
        revolute = [self.kinds[e] == "R" for e in self.joint_elements]
        lever = r[:, :, None, :] - o[:, :, :, None]                   # (3, K, nj, nm)
        w = np.cross(z[:, :, :, None], lever, axis=0)                 # (3, K, nj, nm)
        out = np.zeros((q.shape[0], nj, nj))
        for j in range(nj):
            for l in range(nj):
                if l <= j:
                    if not revolute[l]:
                        continue
                    v = np.cross(z[:, :, l, None], w[:, :, j, :], axis=0)          # (3, K, nm)
                    mask = moved[j]
                else:
                    if revolute[l]:
                        v = np.cross(z[:, :, j, None], w[:, :, l, :], axis=0)
                    else:
                        v = np.cross(z[:, :, j], z[:, :, l], axis=0)[:, :, None] * np.ones(len(masses))
                    mask = moved[l] * moved[j]
                unit = DEG if revolute[l] else 1.0
                out[:, j, l] = np.einsum("ckm,cm,m->k", v, F, mask) * (unit * self.directions[l])
        return out * _NMM_TO_KNM

    # ----------------------------------------------------------------- terms
    def basis(self, q):
        r"""Basis function of each term, :math:`n_j(q) = \sum_t a_t B_t(q)`.

        Returns array, shape (K, n_terms): [kN·m] for ``cJ``, [-] for harmonics.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        cols = []
        if self.gravity_joints:
            tau = self.torques(q)
            cols += [tau[:, j - 1] for j in self.gravity_joints]
        for j, k in self.harmonics:
            angle = k * q[:, j - 1] * DEG
            cols += [np.sin(angle), np.cos(angle)]
        return np.stack(cols, axis=1) if cols else np.zeros((q.shape[0], 0))

    def basis_derivative(self, q):
        r""":math:`\partial B_t / \partial q_l`: array, shape (K, n_terms, n_joints), per deg (or mm)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        K, nj = q.shape
        out = np.zeros((K, self.n_terms, nj))
        if self.gravity_joints:
            dtau = self.torque_derivatives(q)
            for t, j in enumerate(self.gravity_joints):
                out[:, t] = dtau[:, j - 1]
        t = len(self.gravity_joints)
        for j, k in self.harmonics:
            angle = k * q[:, j - 1] * DEG
            out[:, t, j - 1] = k * DEG * np.cos(angle)
            out[:, t + 1, j - 1] = -k * DEG * np.sin(angle)
            t += 2
        return out

    def joint_offsets(self, q, coefficients):
        r""":math:`n_j(q)` [deg or mm] per joint: array, shape (K, n_joints)."""
        B = self.basis(q)
        out = np.zeros((B.shape[0], len(self.joint_elements)))
        for t, j in enumerate(self.term_joints):
            out[:, j - 1] += coefficients[t] * B[:, t]
        return out

    def joint_value_jacobian(self, q, coefficients):
        r""":math:`D_{jl} = \partial(\mathrm{direction}_j q_j + n_j(q)) / \partial q_l`: (K, nj, nj)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        dB = self.basis_derivative(q)
        D = np.zeros((q.shape[0], q.shape[1], q.shape[1]))
        D[:, np.arange(q.shape[1]), np.arange(q.shape[1])] = self.directions
        for t, j in enumerate(self.term_joints):
            D[:, j - 1] += coefficients[t] * dB[:, t]
        return D


#: a joint whose largest gravity torque is below this fraction of the largest joint's has none
ZERO_TORQUE_RTOL = 1e-9


def default_gravity_joints(model_without_terms, limits, n_configs=60, seed=0):
    """Revolute joints whose gravity torque is not identically zero within the joint ``limits``.

    ``n_configs`` configurations drawn uniformly in ``limits`` (n_joints, 2) [deg or mm];
    a torque is zero when its largest magnitude there is below
    :data:`ZERO_TORQUE_RTOL` times the largest torque of any joint.
    """
    lim = np.asarray(limits, dtype=float)
    q = np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], size=(n_configs, lim.shape[0]))
    tau = np.abs(model_without_terms.torques(q)).max(axis=0)
    top = tau.max() if tau.size else 0.0
    revolute = [model_without_terms.kinds[e] == "R" for e in model_without_terms.joint_elements]
    return tuple(j + 1 for j in range(tau.size) if revolute[j] and top > 0 and tau[j] > ZERO_TORQUE_RTOL * top)


def with_terms(robot, gravity_joints=(), harmonics=(), values=None):
    """``robot`` with exactly these non-geometric terms (none: the geometric robot).

    Masses, payload and gravity direction (and the reference geometry) come from
    the robot's own ``[nongeometric]`` table when it has one; otherwise the
    lumped unit mass and gravity along -z. ``values``: nominal coefficients by
    name (default those of the robot's table where it has the term, else 0).

    Parameters
    ----------
    gravity_joints : sequence of int
    harmonics : sequence of (joint, order)
    """
    old = robot.nongeometric
    if not gravity_joints and not harmonics:
        return robot.replace(nongeometric=None)
    if old is None:
        base = NonGeometricModel.for_chain(robot.chain)
    else:
        base = old
    keep = dict(old.values) if old is not None else {}
    keep.update(values or {})
    model = replace(base, gravity_joints=tuple(int(j) for j in gravity_joints),
                    harmonics=tuple((int(j), int(k)) for j, k in harmonics), values={}, bounds={})
    names = set(model.term_names)
    model = replace(model, values={n: v for n, v in keep.items() if n in names},
                    bounds={n: b for n, b in (old.bounds if old is not None else {}).items() if n in names})
    return robot.replace(nongeometric=model)


def robot_default_gravity_joints(robot):
    """The default gravity joints of ``robot`` (its masses, else the lumped wrist mass)."""
    base = robot.nongeometric if robot.nongeometric is not None else NonGeometricModel.for_chain(robot.chain)
    return default_gravity_joints(base, robot.joint_limits)
