r"""Can these data identify these unknowns? Rank of the column-scaled Jacobian.

.. math:: \tilde H = H D^{-1}, \qquad \tilde H^T \tilde H = V \Lambda V^T, \qquad
          s_i = \|\tilde H v_i\| \ (\text{for small } \lambda_i)

The eigen-decomposition of the scaled normal matrix gives the right singular
vectors; a small singular value is then recomputed directly as
:math:`\|\tilde H v_i\|`, which is accurate to rounding of :math:`\tilde H`
itself (not of its square). A singular value below ``rtol`` times the largest
is a combination :math:`\tilde H v \approx 0` that leaves every measurement
unchanged: it is reported by name (the null-space basis brought to reduced
echelon form, so that each combination has one leading unknown), and nothing
is estimated.
"""

from dataclasses import dataclass

import numpy as np

from model.errors import IdentifiabilityError
from model.identifiability import RANK_RTOL

__all__ = ["RankReport", "rank_report", "require_identifiable", "describe_combination"]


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
