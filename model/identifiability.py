r"""Numerical identifiability check of a robot's unknowns.

The measurement Jacobian stacked over random feasible-in-limits configurations,
with station and tool columns, column-scaled, must have full column rank. A
rank deficiency is reported as the dependent combination: the right singular
vector of the smallest singular value, by unknown name.
"""

from dataclasses import dataclass

import numpy as np

from .unknowns import Unknowns, measurement_jacobian

__all__ = ["IdentifiabilityReport", "check_identifiability", "random_configurations"]


@dataclass
class IdentifiabilityReport:
    """Outcome of :func:`check_identifiability`.

    Attributes
    ----------
    names : tuple of str            the unknowns checked
    rank : int                      numerical column rank
    singular_values : array         of the column-scaled stacked Jacobian, descending
    dependent : list of list of (name, coefficient)
        One entry per missing rank: the unknowns of a combination that leaves the
        measurements unchanged (coefficients of unit-norm null vector, |c| > 0.05).
    """

    names: tuple
    rank: int
    singular_values: np.ndarray
    dependent: list

    @property
    def full_rank(self):
        return self.rank == len(self.names)

    def summary(self):
        if self.full_rank:
            ratio = self.singular_values[-1] / self.singular_values[0]
            return (f"identifiable: {len(self.names)} unknowns, full column rank "
                    f"(smallest/largest singular value {ratio:.2e})")
        combos = "; ".join(" ".join(f"{c:+.2f}*{n}" for n, c in combo) for combo in self.dependent)
        return (f"NOT identifiable: rank {self.rank} of {len(self.names)} unknowns; "
                f"dependent combination(s): {combos}")


def random_configurations(robot, n, rng):
    """``n`` configurations drawn uniformly within the joint limits: shape (n, n_joints)."""
    lim = robot.joint_limits
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, robot.n_joints))


def check_identifiability(robot, known=None, fix=(), n_configs=60, seed=0, rtol=1e-9, unknowns=None):
    """Rank of the stacked, column-scaled measurement Jacobian at the nominal geometry."""
    rng = np.random.default_rng(seed)
    if unknowns is None:
        unknowns = Unknowns.build(robot, known=known, fix=fix)
    q = random_configurations(robot, n_configs, rng)
    H = measurement_jacobian(robot, q, unknowns).reshape(-1, unknowns.size)
    scale = np.linalg.norm(H, axis=0)
    scale[scale == 0] = 1.0
    _, s, Vt = np.linalg.svd(H / scale, full_matrices=False)
    rank = int(np.sum(s > rtol * s[0])) if s.size else 0
    dependent = []
    names = unknowns.names
    for v in Vt[rank:]:
        v = v / np.linalg.norm(v)
        order = np.argsort(-np.abs(v))
        dependent.append([(names[i], float(v[i])) for i in order if abs(v[i]) > 0.05])
    return IdentifiabilityReport(names, rank, s, dependent)
