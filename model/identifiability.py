r"""Numerical identifiability check of a robot's unknowns.

The measurement Jacobian stacked over random feasible-in-limits configurations,
with station and tool columns, column-scaled, must have full column rank. A
rank deficiency is reported as the dependent combination: the right singular
vector of the smallest singular value, by unknown name.

The one rank test of robocal (:func:`rank_report`, threshold :data:`RANK_RTOL`):
identification, design, evaluation, ``model show``, model reduction and the
duplicate check of non-geometric terms all use it.
"""

from dataclasses import dataclass

import numpy as np

from .errors import IdentifiabilityError
from .unknowns import Unknowns, measurement_jacobian

#: A unit-scaled column whose part orthogonal to the others (or a singular value relative to the
#: largest) is below this is numerically dependent on them.
RANK_RTOL = 1e-9

__all__ = ["RANK_RTOL", "RankReport", "rank_report", "require_identifiable", "describe_combination",
           "duplicated_terms", "IdentifiabilityReport", "check_identifiability", "column_rank_report",
           "greedy_column_selection", "random_configurations", "scaled_columns"]


@dataclass
class RankReport:
    """Singular values of the column-scaled Jacobian and its null space.

    Attributes
    ----------
    names : tuple of str
    singular_values : array, descending
    rank : int
    null_space : array, shape (n_names, n_names - rank)
        Columns: dependent combinations in the scaled unknowns.
    scale : array, shape (n_names,)
        Column norms D.
    """

    names: tuple
    singular_values: np.ndarray
    rank: int
    null_space: np.ndarray
    scale: np.ndarray

    @property
    def full_rank(self):
        return self.rank == len(self.names)

    @property
    def condition(self):
        """Ratio of the largest to the smallest singular value (inf when rank deficient)."""
        s = self.singular_values
        if s.size == 0:
            return 1.0
        return float(s[0] / s[-1]) if s[-1] > 0 else np.inf


def rank_report(H, names, rtol=RANK_RTOL, N=None, refine_below=1e-4):
    """Rank-revealing decomposition of the whitened Jacobian ``H`` (n_obs, n_x) by columns ``names``.

    ``N`` is :math:`H^T H` when already computed.
    """
    H = np.asarray(H, dtype=float)
    n = H.shape[1]
    if n == 0:
        return RankReport(tuple(names), np.zeros(0), 0, np.zeros((0, 0)), np.zeros(0))
    if N is None:
        N = np.einsum("ri,rj->ij", H, H)
    scale = np.sqrt(np.clip(np.diag(N), 0.0, None))
    safe = np.where(scale > 0, scale, 1.0)
    # SVD of the symmetric PSD scaled normal matrix = its eigen-decomposition (LAPACK's gesdd is
    # also steadier than syevd on busy machines).
    V, lam, _ = np.linalg.svd(N / np.outer(safe, safe))
    s = np.sqrt(lam)
    if s[0] > 0:
        small = np.flatnonzero(s < refine_below * s[0])
        if small.size:
            s[small] = np.linalg.norm((H / safe) @ V[:, small], axis=0)
    order = np.argsort(-s, kind="stable")
    s, V = s[order], V[:, order]
    rank = int(np.sum(s > rtol * s[0])) if s[0] > 0 else 0
    return RankReport(tuple(names), s, rank, V[:, rank:], scale)


def describe_combination(coefficients, names, threshold=0.05):
    """``+1.00*px1 -0.98*S1.tx`` for one combination (largest coefficient first)."""
    c = np.asarray(coefficients, dtype=float)
    big = np.max(np.abs(c))
    c = c / big if big > 0 else c
    order = np.argsort(-np.abs(c))
    return " ".join(f"{c[i]:+.2f}*{names[i]}" for i in order if abs(c[i]) > threshold)


def _echelon(null_space):
    """Null-space basis with one leading unknown per combination (pivoted QR on its transpose)."""
    from scipy.linalg import qr

    B = null_space.T                                   # (k, n)
    _, _, piv = qr(B, pivoting=True, mode="economic")
    k = B.shape[0]
    lead = piv[:k]
    return np.linalg.solve(B[:, lead], B), lead


def require_identifiable(H, names, n_obs, *, source="the measurements", rtol=RANK_RTOL, max_listed=4, N=None):
    """Raise :class:`IdentifiabilityError` unless ``H`` has full column rank and dof > 0.

    Returns the :class:`RankReport` otherwise.
    """
    names = tuple(names)
    rep = rank_report(H, names, rtol=rtol, N=N)
    if not rep.full_rank:
        combos, lead = _echelon(rep.null_space)
        alone = [names[lead[i]] for i in range(combos.shape[0])
                 if np.sum(np.abs(combos[i]) > 1e-6) == 1]
        mixed = [describe_combination(combos[i], names) for i in range(combos.shape[0])
                 if np.sum(np.abs(combos[i]) > 1e-6) > 1]
        involved = sorted({names[j] for j in np.flatnonzero(np.any(np.abs(combos) > 1e-6, axis=0))},
                          key=names.index)
        parts = []
        if alone:
            parts.append(f"{', '.join(alone)} {'is' if len(alone) == 1 else 'are'} not constrained by any "
                         "measurement")
        if mixed:
            listed = "; ".join(f"[{m}]" for m in mixed[:max_listed])
            more = f" and {len(mixed) - max_listed} more" if len(mixed) > max_listed else ""
            parts.append(f"{len(mixed)} combination(s) leave every measurement unchanged: {listed}{more}")
        raise IdentifiabilityError(
            f"{source} cannot identify {', '.join(involved)}: {'; '.join(parts)}; add configurations "
            "(or points) that move them apart, or hold some with --fix / --known", involved)
    dof = n_obs - len(names)
    if dof <= 0:
        raise IdentifiabilityError(
            f"{source} give {n_obs} equations for {len(names)} unknowns: no degrees of freedom are left to "
            "estimate the noise; add measurements", names)
    return rep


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


def scaled_columns(H):
    r"""Columns of ``H`` scaled to unit norm: :math:`H D^{-1}`, :math:`D = \mathrm{diag}(\|h_k\|)`.

    Zero columns stay zero. H : array, shape (n_rows, n_columns), any units.
    """
    H = np.asarray(H, dtype=float)
    scale = np.linalg.norm(H, axis=0)
    scale[scale == 0] = 1.0
    return H / scale


def column_rank_report(H, names, rtol=RANK_RTOL):
    r"""Numerical column rank of ``H`` after column scaling, with the dependent combinations.

    Rank = number of singular values :math:`s_k > \mathrm{rtol}\, s_1` of :math:`H D^{-1}`
    (:func:`rank_report`); each missing rank is reported as a null vector.

    Parameters
    ----------
    H : array, shape (n_rows, n_columns)
        Stacked Jacobian [mm per unit of each unknown].
    names : sequence of str, length n_columns
    rtol : float
        Relative singular-value threshold.

    Returns
    -------
    IdentifiabilityReport
    """
    names = tuple(names)
    rep = rank_report(H, names, rtol=rtol)
    dependent = []
    for v in rep.null_space.T:
        v = v / np.linalg.norm(v)
        if v[np.argmax(np.abs(v))] < 0:
            v = -v
        order = np.argsort(-np.abs(v))
        dependent.append([(names[i], float(v[i])) for i in order if abs(v[i]) > 0.05])
    rank, s = rep.rank, rep.singular_values
    return IdentifiabilityReport(names, rank, s, dependent)


def greedy_column_selection(H, order=None, rtol=1e-8):
    r"""Rank-revealing greedy column selection in a preference order.

    Columns are visited in ``order``; column :math:`h_k` (unit-scaled) is kept when its
    component orthogonal to the span of the columns kept so far,
    :math:`\|(I - Q Q^T) h_k\|`, exceeds ``rtol``; otherwise it depends on them.
    The kept columns are linearly independent and span every visited column.

    Parameters
    ----------
    H : array, shape (n_rows, n_columns)
    order : sequence of int, optional
        Column indices, most preferred first (default 0, 1, ...).
    rtol : float
        Threshold on the orthogonal residual of a unit column.

    Returns
    -------
    kept : list of int
        Column indices kept, in visiting order.
    residuals : dict int -> float
        Orthogonal residual of every visited column when it was visited.
    """
    Hs = scaled_columns(H)
    order = range(Hs.shape[1]) if order is None else order
    basis = np.zeros((Hs.shape[0], 0))
    kept, residuals = [], {}
    for k in order:
        r = Hs[:, k].copy()
        for _ in range(2):  # Gram-Schmidt twice is enough for orthogonality to working precision
            r -= basis @ (basis.T @ r)
        norm = float(np.linalg.norm(r))
        residuals[k] = norm
        if norm > rtol:
            kept.append(k)
            basis = np.column_stack([basis, r / norm])
    return kept, residuals


def check_identifiability(robot, known=None, fix=(), n_configs=60, seed=0, rtol=RANK_RTOL, unknowns=None):
    """Rank of the stacked, column-scaled measurement Jacobian at the nominal geometry.

    ``n_configs`` configurations drawn uniformly within the joint limits
    (``np.random.default_rng(seed)``); unknowns from ``known`` and ``fix``
    (or given); see :func:`column_rank_report`.
    """
    rng = np.random.default_rng(seed)
    if unknowns is None:
        unknowns = Unknowns.build(robot, known=known, fix=fix)
    q = random_configurations(robot, n_configs, rng)
    H = measurement_jacobian(robot, q, unknowns).reshape(-1, unknowns.size)
    return column_rank_report(H, unknowns.names, rtol=rtol)


def duplicated_terms(robot, unknowns, n_configs=60, seed=0):
    r"""Non-geometric terms whose Jacobian columns depend on the other unknowns' columns.

    The measurement Jacobian stacked over ``n_configs`` configurations drawn in the
    joint limits, columns unit-scaled, visited geometric and nuisance unknowns
    first and the non-geometric terms after (:func:`greedy_column_selection`,
    threshold :data:`RANK_RTOL`): a term whose column lies in the span of those
    kept before it duplicates them (a constant term duplicates a joint offset;
    an order-1 sine does not) and is removed.

    Returns
    -------
    dict name -> str
        The removed terms, each with the reason: ``"duplicates +1.00*dq2"`` (the
        combination of unit-scaled columns it equals) or ``"moves no measurement"``.
    """
    key = ("duplicated", unknowns.names, n_configs, seed)
    cache = robot._cache
    if key in cache:
        return dict(cache[key])
    rng = np.random.default_rng(seed)
    q = random_configurations(robot, n_configs, rng)
    H = measurement_jacobian(robot, q, unknowns).reshape(-1, unknowns.size)
    names = unknowns.names
    terms = set(robot.nongeometric_parameter_names)
    order = [i for i, n in enumerate(names) if n not in terms] + [i for i, n in enumerate(names) if n in terms]
    kept, _ = greedy_column_selection(H, order, rtol=RANK_RTOL)
    Hs = scaled_columns(H)
    removed = {}
    for i in order:
        if names[i] not in terms or i in kept:
            continue
        if not np.any(Hs[:, i]):
            removed[names[i]] = "moves no measurement"
            continue
        basis = list(kept)
        coef, *_ = np.linalg.lstsq(Hs[:, basis], Hs[:, i], rcond=None)
        big = np.argsort(-np.abs(coef))
        removed[names[i]] = "duplicates " + " ".join(f"{coef[k]:+.2f}*{names[basis[k]]}" for k in big[:4]
                                                     if abs(coef[k]) > 0.05)
    cache[key] = tuple(removed.items())
    return removed
