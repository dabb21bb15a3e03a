r"""First-order design on many candidates: the multiplicative algorithm.

.. math::
    w_i \leftarrow w_i\, \frac{d_i(w)^\lambda}{\sum_j w_j d_j(w)^\lambda}

with :math:`d_i` the criterion's sensitivities (equivalence theorem) and
:math:`\lambda = 1/2` for L- (test-pose, A) optimality, 1 for D. Each
iteration costs one information matrix and one product of the stacked rows
with a small matrix, so it runs on 10^5 candidates; when the criterion's
sensitivities are linear in :math:`A_i = F_i^T F_i` (L, D:
:math:`d_i = \langle A_i, Q(M)\rangle`) and the packed upper triangles of
the :math:`A_i` fit in ``packed_memory``, both are matrix-vector products with
them instead (several times faster). It is used to rank the
candidates (which ones can carry weight) before the conic solve, and as the
fallback design when the conic solver fails.

A singular information matrix never ends the algorithm with a linear-algebra
error: a singular start is replaced by the uniform design on the candidates
given, an update that makes M singular (weights dropped) is undone and the
last regular design returned, and candidates whose uniform design is singular
raise :class:`SingularDesignError` (a user error naming the cause).
"""

from dataclasses import dataclass

import numpy as np

from model.errors import IdentifiabilityError

from .blas import single_threaded_blas
from .criteria import Criterion, information

__all__ = ["FirstOrderDesign", "SingularDesignError", "multiplicative_design"]


class SingularDesignError(IdentifiabilityError):
    """The candidates given cannot make the information matrix regular (not even uniformly weighted)."""


@dataclass
class FirstOrderDesign:
    """Outcome of :func:`multiplicative_design`.

    weights : array, shape (K,), on the simplex
    sensitivities : array, shape (K,), :math:`d_i` at the final weights
    value : float, criterion value at the final weights
    efficiency : float, certified lower bound (equivalence theorem) on the candidates given
    iterations : int
    """

    weights: np.ndarray
    sensitivities: np.ndarray
    value: float
    efficiency: float
    iterations: int


def multiplicative_design(F, criterion, *, weights=None, iterations=100, target_efficiency=0.999,
                          drop_below=1e-6, check_every=10, packed_memory=2 ** 27, packed_iterations=50):
    r"""Multiplicative algorithm for the criterion on candidates F.

    Parameters
    ----------
    F : array, shape (K, rows, n)
        Measurement rows of each candidate (column-scaled).
    criterion : doe.criteria.Criterion
    weights : array, shape (K,), optional
        Starting design (default uniform).
    iterations : int
        Maximum number of iterations.
    target_efficiency : float
        Stop early when the certified efficiency reaches it.
    drop_below : float
        Weights below ``drop_below`` times the largest are set to zero (the
        multiplicative update keeps zeros, so they are not computed again).
    check_every : int
        Iterations between efficiency checks.
    packed_memory : int
        Bytes the packed matrices :math:`F_i^T F_i` may take (they are used when they fit
        and the criterion has :meth:`~doe.criteria.Criterion.sensitivity_matrix`); 0 never.
    packed_iterations : int
        Fewest ``iterations`` for which they are used (packing costs about as much as a few
        iterations on the rows).

    Returns
    -------
    FirstOrderDesign

    Raises
    ------
    SingularDesignError
        When the uniform design on the K candidates has a singular information
        matrix (no design on them has a regular one).
    """
    with single_threaded_blas():
        return _multiplicative(F, criterion, weights, iterations, target_efficiency, drop_below, check_every,
                               packed_memory if iterations >= packed_iterations else 0)


class _Rows:
    """Candidates as their rows F (K, r, n): information and sensitivities from F."""

    def __init__(self, F):
        self.F = F

    def subset(self, idx):
        return _Rows(self.F[idx])

    def information(self, w):
        return information(self.F, w)

    def sensitivities(self, criterion, M):
        return criterion.sensitivities(M, self.F)


class _PackedRows:
    r"""Candidates as the packed upper triangles of :math:`A_i = F_i^T F_i` (K, n(n+1)/2):
    :math:`M = \sum_i w_i A_i` and :math:`d_i = \langle A_i, Q\rangle` are matrix-vector products."""

    def __init__(self, A, n):
        self.A, self.n = A, n
        self.rows, self.cols = np.triu_indices(n)
        self.twice = np.where(self.rows == self.cols, 1.0, 2.0)        # off-diagonals count twice

    @classmethod
    def from_rows(cls, F, chunk=512):
        K, _, n = F.shape
        rows, cols = np.triu_indices(n)
        upper = rows * n + cols
        A = np.empty((K, rows.size))
        for start in range(0, K, chunk):
            Fc = F[start:start + chunk]
            full = np.matmul(np.swapaxes(Fc, 1, 2), Fc).reshape(Fc.shape[0], n * n)
            np.take(full, upper, axis=1, out=A[start:start + chunk])
        return cls(A, n)

    def subset(self, idx):
        return _PackedRows(self.A[idx], self.n)

    def information(self, w):
        M = np.empty((self.n, self.n))
        v = w @ self.A
        M[self.rows, self.cols] = v
        M[self.cols, self.rows] = v
        return M

    def sensitivities(self, criterion, M):
        Q = criterion.sensitivity_matrix(M)
        if Q is None:
            return np.full(self.A.shape[0], np.inf)
        return self.A @ (Q[self.rows, self.cols] * self.twice)


def _candidates(F, criterion, packed_memory):
    """_PackedRows when the criterion allows it and they fit in packed_memory bytes, else _Rows."""
    K, _, n = F.shape
    linear = type(criterion).sensitivity_matrix is not Criterion.sensitivity_matrix
    if linear and K * (n * (n + 1) // 2) * 8 <= packed_memory:
        return _PackedRows.from_rows(F)
    return _Rows(F)


def _regular(criterion, M, candidates=None):
    """Sensitivities of the candidates at M (True without them), or None when M is singular.

    Singular: a non-finite criterion value or non-finite sensitivities (or a
    linear-algebra error computing them).
    """
    try:
        if not np.all(np.isfinite(criterion.value(M))):
            return None
        if candidates is None:
            return True
        d = candidates.sensitivities(criterion, M)
    except np.linalg.LinAlgError:
        return None
    return d if np.all(np.isfinite(d)) else None


def _multiplicative(F, criterion, weights, iterations, target_efficiency, drop_below, check_every, packed_memory):
    F = np.asarray(F, dtype=float)
    K = F.shape[0]
    w = np.full(K, 1.0 / K) if weights is None else np.asarray(weights, dtype=float).copy()
    w /= w.sum()
    M = information(F, w)
    if weights is not None and _regular(criterion, M) is None:
        w = np.full(K, 1.0 / K)                      # a singular start: the uniform design instead
        M = information(F, w)
    if _regular(criterion, M) is None:
        raise SingularDesignError(
            f"the {K} candidate poses cannot identify every unknown: their information matrix is "
            "singular even with equal weights; give more or other candidate poses (--candidates, "
            "--candidates-file) or hold some unknowns with --fix / --known")
    lam = criterion.exponent
    everyone = _candidates(F, criterion, packed_memory)
    active = np.flatnonzero(w > 0)
    Fa = everyone if active.size == K else everyone.subset(active)
    wa = w[active]
    last = (active, Fa, wa.copy())                   # the last regular design (the start is)
    it = 0
    for it in range(1, iterations + 1):
        if it > 1:
            M = Fa.information(wa)
        d = _regular(criterion, M, Fa)
        if d is None:
            # The last update dropped the candidates that kept M regular: undo it and stop.
            active, Fa, wa = last
            it -= 1
            break
        if it % check_every == 0:
            d_all = _regular(criterion, M, everyone)
            if d_all is not None and criterion.reference(M) / np.max(d_all) >= target_efficiency:
                break
        last = (active, Fa, wa.copy())
        wa = wa * np.maximum(d / float(criterion.reference(M)), 0.0) ** lam
        keep = wa >= drop_below * wa.max()
        wa = wa / wa[keep].sum()
        if np.count_nonzero(keep) < 0.8 * keep.size:
            # Compact the working arrays once enough candidates have dropped out.
            active, Fa, wa = active[keep], Fa.subset(keep), wa[keep]
        else:
            wa[~keep] = 0.0
    # The final design, its sensitivities and certificate from the rows themselves.
    rows = _Rows(F)
    w = np.zeros(K)
    w[active] = wa
    M = information(F, w)
    d = _regular(criterion, M, rows)
    if d is None:
        # Only after the last update: return the design before it (regular by construction).
        active, _, wa = last
        w = np.zeros(K)
        w[active] = wa
        M = information(F, w)
        d = criterion.sensitivities(M, F)
    eff = float(criterion.efficiency(M, F))
    return FirstOrderDesign(w, d, float(criterion.value(M)), eff, it)
