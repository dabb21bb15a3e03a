r"""Design criteria on the information matrix, with the derivatives design needs.

Every criterion is a function :math:`\Phi(M)` to *minimise*, with

* ``value(M)``: :math:`\Phi`, batched over leading axes, ``inf`` when M cannot
  support the estimate;
* ``gradient(M)``: :math:`\partial\Phi/\partial M` (symmetric), for the
  continuous refinement of poses;
* ``sensitivities(M, F)``: :math:`d_i(M)`, the directional quantity of the
  equivalence theorem for each candidate, with :math:`\sum_i w_i d_i = `
  ``reference(M)`` at :math:`M = M(w)`;
* ``efficiency(M, F)``: a certified lower bound on the efficiency of the
  design with information M among all designs on the candidates F;
* ``exchanged_values(M, F_out, a, F_in)`` and ``added_values(M, F, b)``: the
  values of every trial move of the exchange step, by low-rank updates of one
  factorisation of M for the L- and D-criteria (see :func:`low_rank_exchange`).

The criteria (SPEC, "Test-pose criterion rho0"):

``test-pose`` (L-optimality)
    :math:`\Phi = \mathrm{trace}(C^T M^{-1} C)` with :math:`C = J_0^T/\sqrt{n_0}`, so
    :math:`\rho_0 = \sigma\sqrt{\Phi}`; :math:`d_i = \|F_i M^{-1} C\|_F^2`,
    efficiency :math:`\ge \Phi / \max_i d_i`.
``A``
    The same with :math:`C = E_\pi` (trace of the :math:`\pi` block of
    :math:`M^{-1}`, nuisance marginalised, in SPEC units).
``D``
    :math:`\Phi = \log\det (M^{-1})_{\pi\pi} = -\log\det M + \log\det M_{nn}`;
    :math:`d_i = \mathrm{tr}(F_i M^{-1} F_i^T) - \mathrm{tr}(F_{i,n} M_{nn}^{-1} F_{i,n}^T)`,
    efficiency (of :math:`\det^{1/p}`) :math:`\ge p / \max_i d_i`.
``E``
    :math:`\Phi = \lambda_{\max}((M^{-1})_{\pi\pi}) = 1/\lambda_{\min}(S)`, S the Schur
    complement of the nuisance block; efficiency
    :math:`\ge \lambda_{\min}(S) / \max_i \sum_k \alpha_k \|F_i z_k\|^2`.

The matrices may be expressed in column-scaled coordinates
:math:`\tilde F = F\,\mathrm{diag}(s)`; the criteria then carry the scale so
that their values stay those of SPEC units (D up to the constant
:math:`2\sum_\pi \log s`, reported through :meth:`DCriterion.spec_value`).
"""

import numpy as np

__all__ = ["Criterion", "LCriterion", "DCriterion", "ECriterion", "make_criterion",
           "information", "batched_cholesky", "condition_number", "low_rank_exchange", "CRITERIA"]

CRITERIA = ("test-pose", "D", "A", "E")


def information(F, weights):
    r""":math:`M = \sum_i w_i F_i^T F_i`.

    Parameters
    ----------
    F : array, shape (K, rows, n)
    weights : array, shape (K,)

    Returns
    -------
    array, shape (n, n)
    """
    F = np.asarray(F, dtype=float)
    w = np.asarray(weights, dtype=float)
    keep = w > 0
    if not np.all(keep):
        F, w = F[keep], w[keep]
    K, r, n = F.shape
    Fw = (F * np.sqrt(w)[:, None, None]).reshape(K * r, n)
    M = Fw.T @ Fw
    return 0.5 * (M + M.T)


def batched_cholesky(M, rcond=1e-10):
    """Cholesky factors of a stack of matrices, flagging those that are not safely positive definite.

    A matrix counts as singular when its smallest squared Cholesky pivot is below
    ``rcond`` times its largest diagonal entry (about a condition number above
    1/rcond): design must keep every unknown identifiable, including those the
    test pose does not see.

    Returns ``(L, ok)``: L of shape (..., n, n) (identity where not ok) and ok of bool shape (...).
    """
    M = np.asarray(M, dtype=float)
    shape = M.shape[:-2]
    n = M.shape[-1]
    flat = M.reshape(-1, n, n)
    try:
        L = np.linalg.cholesky(flat)
        ok = np.ones(flat.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        L = np.empty_like(flat)
        ok = np.zeros(flat.shape[0], dtype=bool)
        for i, Mi in enumerate(flat):
            try:
                L[i] = np.linalg.cholesky(Mi)
                ok[i] = True
            except np.linalg.LinAlgError:
                L[i] = np.eye(n)
    # A factor with a negligible pivot is as good as singular.
    diag = np.diagonal(L, axis1=-2, axis2=-1)
    scale = np.sqrt(np.max(np.abs(np.diagonal(flat, axis1=-2, axis2=-1)), axis=-1))
    ok &= np.min(diag, axis=-1) ** 2 > rcond * np.maximum(scale, 1e-300) ** 2
    if not np.all(ok):
        L[~ok] = np.eye(n)
    return L.reshape(shape + (n, n)), ok.reshape(shape)


def _solve_spd(L, B):
    """X = M^-1 B from Cholesky factors L (..., n, n); B (..., n, k)."""
    Y = np.linalg.solve(L, B)
    return np.linalg.solve(np.swapaxes(L, -1, -2), Y)


def low_rank_exchange(L, F_out, a, F_in, H=None, *, pivot_tolerance=1e-6):
    r"""Changes of :math:`\log\det` and of :math:`\mathrm{trace}(C^T M^{-1} C)` for every trial move.

    For :math:`M = L L^T`, the removal :math:`B_i = M - a_i F_i^T F_i` (``F_out``) and the
    addition :math:`M_{ij} = B_i + a_i \Phi_j^T \Phi_j` (``F_in``), with
    :math:`V = \Phi L^{-T}`, :math:`R_i = I - a_i V_i V_i^T = T_i T_i^T`,
    :math:`W_i = T_i^{-1} V_i`, :math:`Y_{ij} = V_j W_i^T` and :math:`h = L^{-1} C`
    (Woodbury twice, one factorisation of M for all moves):

    .. math::
        S_{ij} = I + a_i\,(V_j V_j^T + a_i Y_{ij} Y_{ij}^T) = I + a_i \Phi_j B_i^{-1} \Phi_j^T,

        \log\det M_{ij} - \log\det M = \log\det R_i + \log\det S_{ij},

        \mathrm{tr}(C^T M_{ij}^{-1} C) - \mathrm{tr}(C^T M^{-1} C) = a_i \|W_i h\|_F^2
        - \mathrm{tr}(U_{ij}^T S_{ij}^{-1} U_{ij}), \quad
        U_{ij} = \sqrt{a_i}\,V_j (h + a_i W_i^T W_i h) = \sqrt{a_i}\,\Phi_j B_i^{-1} C.

    Parameters
    ----------
    L : array, shape (n, n)
        Lower Cholesky factor of M.
    F_out : array, shape (m, r_out, n)
        Rows of the measurements removed (zeros for a pure addition).
    a : array, shape (m,), > 0
        Weight moved: :math:`a_i` measurements leave :math:`F_i` and go to :math:`\Phi_j`.
    F_in : array, shape (P, r_in, n)
        Rows of the candidates added.
    H : array, shape (n, k), optional
        :math:`L^{-1} C`; without it the trace changes are not computed.
    pivot_tolerance : float
        A removal whose :math:`R_i` has a squared Cholesky pivot below this (``B_i`` close to
        singular, where the update loses accuracy) is flagged not ok.

    Returns
    -------
    dlogdet : array, shape (m, P)
    dtrace : array, shape (m, P), or None without H
    ok : array of bool, shape (m,)
        Rows whose removal keeps :math:`B_i` safely positive definite; the other rows hold
        meaningless numbers.
    """
    from scipy.linalg import solve_triangular

    F_out = np.asarray(F_out, dtype=float)
    F_in = np.asarray(F_in, dtype=float)
    a = np.asarray(a, dtype=float)
    m, r_out, n = F_out.shape
    P, r_in, _ = F_in.shape
    V_in = solve_triangular(L, F_in.reshape(-1, n).T, lower=True, check_finite=False).T.reshape(P, r_in, n)
    V_out = solve_triangular(L, F_out.reshape(-1, n).T, lower=True, check_finite=False).T.reshape(m, r_out, n)
    R = np.eye(r_out) - a[:, None, None] * (V_out @ np.swapaxes(V_out, 1, 2))
    T, ok = batched_cholesky(R, rcond=0.0)
    ok &= np.min(np.diagonal(T, axis1=1, axis2=2), axis=1) ** 2 > pivot_tolerance
    T[~ok] = np.eye(r_out)
    W = np.linalg.solve(T, V_out)                                        # (m, r_out, n)
    logdet_R = 2.0 * np.sum(np.log(np.diagonal(T, axis1=1, axis2=2)), axis=1)
    # Y[i, j] = V_j W_i^T: one product for all pairs.
    Y = (V_in.reshape(P * r_in, n) @ W.reshape(m * r_out, n).T).reshape(P, r_in, m, r_out)
    Y = Y.transpose(2, 0, 1, 3)                                          # (m, P, r_in, r_out)
    S = (V_in @ np.swapaxes(V_in, 1, 2))[None] + a[:, None, None, None] * (Y @ np.swapaxes(Y, 2, 3))
    S *= a[:, None, None, None]
    S += np.eye(r_in)
    Q = np.linalg.cholesky(S)                                            # S >= I: positive definite
    dlogdet = logdet_R[:, None] + 2.0 * np.sum(np.log(np.diagonal(Q, axis1=2, axis2=3)), axis=2)
    if H is None:
        return dlogdet, None, ok
    g = W @ H                                                            # (m, r_out, k)
    # U_ij = sqrt(a_i) V_j e_i with e_i = h + a_i W_i^T W_i h: one product for all pairs.
    k = H.shape[1]
    E = np.sqrt(a)[:, None, None] * (H[None] + a[:, None, None] * (np.swapaxes(W, 1, 2) @ g))
    U = (V_in.reshape(P * r_in, n) @ E.transpose(1, 0, 2).reshape(n, m * k)).reshape(P, r_in, m, k)
    U = U.transpose(2, 0, 1, 3)                                          # (m, P, r_in, k)
    Z = _forward_substitution(Q, U)                                     # Q^-1 U
    dtrace = a[:, None] * np.sum(g * g, axis=(1, 2))[:, None] - np.sum(Z * Z, axis=(2, 3))
    return dlogdet, dtrace, ok


def _forward_substitution(Q, U):
    """Z = Q^-1 U for lower-triangular Q (..., r, r) and U (..., r, k), vectorized over the stack
    (worked with the stack as the last, contiguous axis)."""
    Qt = np.moveaxis(Q, (-2, -1), (0, 1)).copy()                         # (r, r, ...)
    Z = np.moveaxis(U, (-2, -1), (0, 1)).copy()                          # (r, k, ...)
    for k in range(Qt.shape[0]):
        for j in range(k):
            Z[k] -= Qt[k, j][None] * Z[j]
        Z[k] /= Qt[k, k][None]
    return np.moveaxis(Z, (0, 1), (-2, -1))


def _low_rank_pays(M, F_out, F_in):
    """Whether the updates (on r x r matrices) are cheaper than factorising each n x n trial:
    when the rows are at most half the unknowns."""
    return 2 * max(F_out.shape[1], F_in.shape[1]) <= M.shape[-1]


def _direct_exchanged_values(criterion, M, F_out, a, F_in, A_out=None, A_in=None):
    """Phi(M - a_i F_i^T F_i + a_i Phi_j^T Phi_j) by full evaluation, (m, P)."""
    if A_in is None:
        A_in = np.matmul(np.swapaxes(F_in, 1, 2), F_in)
    if A_out is None:
        A_out = np.matmul(np.swapaxes(F_out, 1, 2), F_out)
    out = np.empty((F_out.shape[0], F_in.shape[0]))
    for i, ai in enumerate(a):
        base = M - ai * A_out[i]
        out[i] = criterion.value(base[None] + ai * A_in)
    return out


def condition_number(M):
    """Condition number of M after scaling it to unit diagonal (inf when singular)."""
    M = np.asarray(M, dtype=float)
    d = np.sqrt(np.diag(M))
    if np.any(d <= 0):
        return np.inf
    ev = np.linalg.eigvalsh(M / np.outer(d, d))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf


class Criterion:
    """Base class: see the module docstring for the contract."""

    name = ""
    #: exponent of the multiplicative algorithm (w <- w (d / reference)^exponent)
    exponent = 0.5

    def value(self, M):
        raise NotImplementedError

    def gradient(self, M):
        raise NotImplementedError

    def sensitivities(self, M, F):
        raise NotImplementedError

    def reference(self, M):
        raise NotImplementedError

    def sensitivity_matrix(self, M):
        r"""Q with :math:`d_i = \langle F_i^T F_i, Q\rangle` for every candidate, when the
        sensitivities are linear in :math:`F_i^T F_i` (L, D): array, shape (n, n), symmetric;
        None when they are not (E), or when M is singular."""
        return None

    def blockwise(self, M, F_sample):
        """The criterion whose :meth:`sensitivities` at M are a function of each candidate's rows
        alone, so that blocks of candidates give the same :math:`d_i` as all of them at once and
        ``reference(M) / max_i d_i`` over the blocks is the certificate (``F_sample``: rows of
        candidates that choose what the certificate depends on, for E). L and D: itself."""
        return self

    def relative_efficiency(self, value, best):
        r"""Efficiency of a design of value ``value`` against one of value ``best``:
        :math:`\Phi_{best}/\Phi` (test-pose, A, E; D overrides), at most 1."""
        return min(1.0, best / value) if value > 0 and np.isfinite(value) else 0.0

    def tolerated_value(self, best, tolerance):
        r"""Largest value whose efficiency against a design of value ``best`` is ``1 - tolerance``:
        :math:`\Phi_{best}/(1 - \epsilon)` (test-pose, A, E; D overrides)."""
        return best / (1.0 - tolerance)

    def efficiency(self, M, F):
        """Lower bound on Phi-efficiency: ``reference(M) / max_i d_i`` (see subclasses)."""
        d = self.sensitivities(M, F)
        dmax = float(np.max(d))
        ref = float(self.reference(M))
        if not np.isfinite(ref) or dmax <= 0:
            return 0.0
        return min(1.0, ref / dmax)

    def exchanged_values(self, M, F_out, a, F_in, *, A_out=None, A_in=None):
        r"""Values of every trial move :math:`\Phi(M - a_i F_i^T F_i + a_i \Phi_j^T \Phi_j)`.

        Parameters
        ----------
        M : array, shape (n, n)
        F_out : array, shape (m, r_out, n)
            Rows of the measurements that leave (``a_i`` of them each).
        a : array, shape (m,), > 0
        F_in : array, shape (P, r_in, n)
            Rows of the candidates that receive them.
        A_out, A_in : array, shape (m, n, n) and (P, n, n), optional
            :math:`F^T F` of both when at hand (for trials evaluated in full).

        Returns
        -------
        array, shape (m, P)
            ``inf`` where :meth:`value` calls the trial singular. Low-rank
            implementations (L, D) skip that test when M and :math:`B_i` are safely
            regular: a move chosen from these values is to be confirmed with :meth:`value`.
        """
        M = np.asarray(M, dtype=float)
        return _direct_exchanged_values(self, M, np.asarray(F_out, float), np.asarray(a, float),
                                        np.asarray(F_in, float), A_out, A_in)

    def added_values(self, M, F, b=1.0, *, A=None):
        r""":math:`\Phi(M + b\, F_j^T F_j)` for every candidate j: array, shape (P,) (see
        :meth:`exchanged_values`; A: the :math:`F_j^T F_j` when at hand)."""
        F = np.asarray(F, dtype=float)
        n = F.shape[2]
        zero = np.zeros((1, 1, n))
        return self.exchanged_values(M, zero, np.array([float(b)]), F, A_out=np.zeros((1, n, n)), A_in=A)[0]

    def spec_value(self, M):
        """Value in SPEC units (differs from :meth:`value` only for D in scaled coordinates)."""
        return self.value(M)


class LCriterion(Criterion):
    r"""L-optimality :math:`\Phi = \mathrm{trace}(C^T M^{-1} C)`.

    Parameters
    ----------
    C : array, shape (n, k)
        For the test-pose criterion :math:`J_0^T/\sqrt{n_0}` [mm per unit, scaled
        coordinates]; for A, the scaled selection of the robot parameters.
    name : str
    """

    exponent = 0.5

    def __init__(self, C, name="test-pose"):
        self.C = np.asarray(C, dtype=float)
        self.name = name

    def _G(self, M):
        L, ok = batched_cholesky(M)
        C = np.broadcast_to(self.C, L.shape[:-2] + self.C.shape)
        return _solve_spd(L, C), ok

    def value(self, M):
        G, ok = self._G(M)
        phi = np.einsum("...ak,ak->...", G, self.C)
        return np.where(ok, phi, np.inf)

    def gradient(self, M):
        G, ok = self._G(M)
        if not ok:
            raise np.linalg.LinAlgError("singular information matrix")
        return -G @ G.T

    def reference(self, M):
        return self.value(M)

    def exchanged_values(self, M, F_out, a, F_in, *, A_out=None, A_in=None):
        """See :meth:`Criterion.exchanged_values`; by :func:`low_rank_exchange` when M is regular
        (and the rows are at most half the unknowns; otherwise in full)."""
        from scipy.linalg import solve_triangular

        M = np.asarray(M, dtype=float)
        F_out, F_in, a = np.asarray(F_out, float), np.asarray(F_in, float), np.asarray(a, float)
        L, ok = batched_cholesky(M)
        if not ok or not _low_rank_pays(M, F_out, F_in):
            return _direct_exchanged_values(self, M, F_out, a, F_in, A_out, A_in)
        H = solve_triangular(L, self.C, lower=True, check_finite=False)
        _, dtrace, rows_ok = low_rank_exchange(L, F_out, a, F_in, H)
        values = float(np.sum(H * H)) + dtrace
        if not np.all(rows_ok):
            values[~rows_ok] = _direct_exchanged_values(self, M, F_out[~rows_ok], a[~rows_ok], F_in,
                                                        None if A_out is None else A_out[~rows_ok], A_in)
        return values

    def sensitivity_matrix(self, M):
        r""":math:`Q = M^{-1} C C^T M^{-1}` (:math:`d_i = \|F_i M^{-1} C\|_F^2`), None when M is singular."""
        G, ok = self._G(M)
        return G @ G.T if ok else None

    def sensitivities(self, M, F):
        G, ok = self._G(M)
        if not ok:
            return np.full(F.shape[0], np.inf)
        K, r, n = F.shape
        FG = F.reshape(K * r, n) @ G
        return np.sum(FG.reshape(K, -1) ** 2, axis=1)


class DCriterion(Criterion):
    r"""D-optimality on the robot parameters, nuisance marginalised.

    :math:`\Phi = \log\det(M^{-1})_{\pi\pi} = -\log\det M + \log\det M_{nn}`.

    Parameters
    ----------
    n_parameters : int
        p, the leading unknowns being the robot parameters; the rest are nuisance.
    log_scale : float
        :math:`2\sum_\pi \log s_\pi` of the column scaling, for :meth:`spec_value`.
    """

    name = "D"
    exponent = 1.0

    def __init__(self, n_parameters, log_scale=0.0):
        self.p = int(n_parameters)
        self.log_scale = float(log_scale)

    def value(self, M):
        M = np.asarray(M, dtype=float)
        L, ok = batched_cholesky(M)
        logdet = 2.0 * np.sum(np.log(np.diagonal(L, axis1=-2, axis2=-1)), axis=-1)
        if M.shape[-1] > self.p:
            Ln, okn = batched_cholesky(M[..., self.p:, self.p:])
            logdet -= 2.0 * np.sum(np.log(np.diagonal(Ln, axis1=-2, axis2=-1)), axis=-1)
            ok = ok & okn
        return np.where(ok, -logdet, np.inf)

    def spec_value(self, M):
        return self.value(M) + self.log_scale

    def relative_efficiency(self, value, best):
        r"""D-efficiency :math:`\exp((\Phi_{best} - \Phi)/p)`, at most 1."""
        return min(1.0, float(np.exp((best - value) / self.p))) if np.isfinite(value) else 0.0

    def tolerated_value(self, best, tolerance):
        r"""D-efficiency :math:`\exp((\Phi_{best} - \Phi)/p) = 1 - \epsilon` solved for :math:`\Phi`."""
        return best - self.p * np.log1p(-tolerance)

    def gradient(self, M):
        Minv = np.linalg.inv(M)
        G = -Minv
        if M.shape[0] > self.p:
            G[self.p:, self.p:] += np.linalg.inv(M[self.p:, self.p:])
        return 0.5 * (G + G.T)

    def reference(self, M):
        return float(self.p)

    def exchanged_values(self, M, F_out, a, F_in, *, A_out=None, A_in=None):
        """See :meth:`Criterion.exchanged_values`; by :func:`low_rank_exchange` on M and on its
        nuisance block when both are regular (and the rows are at most half the unknowns;
        otherwise in full)."""
        M = np.asarray(M, dtype=float)
        F_out, F_in, a = np.asarray(F_out, float), np.asarray(F_in, float), np.asarray(a, float)
        p = self.p
        L, ok = batched_cholesky(M)
        nuisance = M.shape[-1] > p
        if nuisance:
            Ln, okn = batched_cholesky(M[p:, p:])
            ok = ok & okn
        if not ok or not _low_rank_pays(M, F_out, F_in):
            return _direct_exchanged_values(self, M, F_out, a, F_in, A_out, A_in)
        phi = -2.0 * float(np.sum(np.log(np.diag(L))))
        dlogdet, _, rows_ok = low_rank_exchange(L, F_out, a, F_in)
        values = phi - dlogdet
        if nuisance:
            phi_n = 2.0 * float(np.sum(np.log(np.diag(Ln))))
            dlogdet_n, _, rows_ok_n = low_rank_exchange(Ln, F_out[..., p:], a, F_in[..., p:])
            values += phi_n + dlogdet_n
            rows_ok = rows_ok & rows_ok_n
        if not np.all(rows_ok):
            values[~rows_ok] = _direct_exchanged_values(self, M, F_out[~rows_ok], a[~rows_ok], F_in,
                                                        None if A_out is None else A_out[~rows_ok], A_in)
        return values

    def sensitivity_matrix(self, M):
        r""":math:`Q = M^{-1} - \mathrm{diag}(0, M_{nn}^{-1})`, None when M is singular."""
        L, ok = batched_cholesky(M)
        if not ok:
            return None
        n = L.shape[0]
        Linv = np.linalg.inv(L)
        Q = Linv.T @ Linv
        if n > self.p:
            Ln, _ = batched_cholesky(M[self.p:, self.p:])
            Lninv = np.linalg.inv(Ln)
            Q[self.p:, self.p:] -= Lninv.T @ Lninv
        return 0.5 * (Q + Q.T)

    def sensitivities(self, M, F):
        L, ok = batched_cholesky(M)
        if not ok:
            return np.full(F.shape[0], np.inf)
        K, r, n = F.shape
        # d_i = ||F_i L^-T||^2 - ||F_in Ln^-T||^2, as one product each with the small inverses.
        Linv = np.linalg.inv(L)
        G = Linv.T
        if n > self.p:
            Ln, _ = batched_cholesky(M[self.p:, self.p:])
            Gn = np.linalg.inv(Ln).T
            # Stack both so F is read once: columns (L^-T | [0; Ln^-T]).
            G = np.concatenate([G, np.vstack([np.zeros((self.p, n - self.p)), Gn])], axis=1)
        X = (F.reshape(K * r, n) @ G).reshape(K, r, -1)
        X *= X
        d = X[:, :, :n].sum(axis=(1, 2))
        if n > self.p:
            d -= X[:, :, n:].sum(axis=(1, 2))
        return d

    def efficiency(self, M, F):
        """Lower bound on the D-efficiency :math:`(\\det S / \\det S^*)^{1/p} \\ge p / \\max_i d_i`."""
        return super().efficiency(M, F)


class ECriterion(Criterion):
    r"""E-optimality on the robot parameters, nuisance marginalised.

    :math:`\Phi = \lambda_{\max}(\mathrm{diag}(s_\pi)\,(\tilde M^{-1})_{\pi\pi}\,\mathrm{diag}(s_\pi))`,
    the largest variance direction of the :math:`\pi` block of :math:`M^{-1}` in SPEC units.

    Parameters
    ----------
    n_parameters : int
    parameter_scale : array, shape (p,)
        Column scale :math:`s_\pi` of the robot parameters (ones when unscaled).
    eigen_tolerance : float
        Eigenvalues of the Schur complement within this relative distance of the
        smallest enter the certificate.
    """

    name = "E"
    exponent = 0.5

    def __init__(self, n_parameters, parameter_scale=None, eigen_tolerance=0.05, dual=None, dual_only=False):
        self.p = int(n_parameters)
        self.s = np.ones(self.p) if parameter_scale is None else np.asarray(parameter_scale, float)
        self.eigen_tolerance = eigen_tolerance
        self.dual = None if dual is None else np.asarray(dual, dtype=float)
        self.dual_only = bool(dual_only and dual is not None)

    def with_dual(self, Z):
        """The same criterion whose certificate also tries the PSD matrix Z (e.g. an SDP dual)."""
        return ECriterion(self.p, self.s, self.eigen_tolerance, Z)

    def blockwise(self, M, F_sample):
        r"""The criterion whose certificate uses one PSD matrix :math:`Z = \sum_k \alpha_k z_k z_k^T`
        for every candidate: the mixture :math:`\alpha` chosen on ``F_sample`` (any :math:`\alpha`
        on the simplex gives a valid bound, see :meth:`efficiency`), or the SDP dual when that
        bound is smaller there."""
        z, alpha, _ = self._mixture(M, np.asarray(F_sample, dtype=float))
        Z = (z * alpha) @ z.T
        if self.dual is not None:
            mine = ECriterion(self.p, self.s, self.eigen_tolerance, Z, dual_only=True)
            theirs = ECriterion(self.p, self.s, self.eigen_tolerance, self.dual, dual_only=True)
            d_mine, d_theirs = mine._dual_mixture(F_sample), theirs._dual_mixture(F_sample)
            if d_theirs is not None and (d_mine is None or np.max(d_theirs) < np.max(d_mine)):
                return theirs
            return mine
        return ECriterion(self.p, self.s, self.eigen_tolerance, Z, dual_only=True)

    def _schur(self, M):
        M = np.asarray(M, dtype=float)
        p = self.p
        S = M[..., :p, :p]
        if M.shape[-1] > p:
            Ln, ok = batched_cholesky(M[..., p:, p:])
            X = np.linalg.solve(Ln, M[..., p:, :p])
            S = S - np.swapaxes(X, -1, -2) @ X
        else:
            ok = np.ones(M.shape[:-2], dtype=bool)
        return S / np.outer(self.s, self.s), ok

    def value(self, M):
        S, ok = self._schur(M)
        lam = np.linalg.eigvalsh(S)[..., 0]
        scale = np.max(np.abs(np.diagonal(S, axis1=-2, axis2=-1)), axis=-1)
        ok = ok & (lam > 1e-12 * scale)
        return np.where(ok, 1.0 / np.where(ok, lam, 1.0), np.inf)

    def _directions(self, M):
        """Eigen-directions z_k (n, K) of the near-smallest eigenvalues, and lambda_min."""
        S, ok = self._schur(M)
        lam, U = np.linalg.eigh(S)
        near = lam <= lam[0] * (1.0 + self.eigen_tolerance)
        u = U[:, near] / self.s[:, None]
        n = M.shape[0]
        z = np.zeros((n, u.shape[1]))
        z[:self.p] = u
        if n > self.p:
            z[self.p:] = -np.linalg.solve(M[self.p:, self.p:], M[self.p:, :self.p] @ u)
        return z, lam[0]

    def gradient(self, M):
        z, lam = self._directions(M)
        z = z[:, :1]
        return -(z @ z.T) / lam ** 2

    def reference(self, M):
        return 1.0 / self.value(M)

    def _mixture(self, M, F):
        """Directions z (n, k), the mixture alpha (k,) minimising max_i g_i over F, and g (K,)."""
        from scipy.optimize import linprog

        z, lam = self._directions(M)
        K, r, n = F.shape
        G = np.sum((F.reshape(K * r, n) @ z).reshape(K, r, -1) ** 2, axis=1)   # (K, n_dirs)
        if G.shape[1] == 1:
            return z, np.ones(1), G[:, 0]
        # min_{alpha, t} t  s.t.  G alpha <= t, sum alpha = 1, alpha >= 0
        k = G.shape[1]
        res = linprog(np.r_[np.zeros(k), 1.0], A_ub=np.c_[G, -np.ones(K)], b_ub=np.zeros(K),
                      A_eq=np.r_[np.ones(k), 0.0][None, :], b_eq=[1.0],
                      bounds=[(0, None)] * k + [(None, None)], method="highs")
        alpha = np.maximum(res.x[:k], 0.0) if res.status == 0 else np.eye(k)[0]
        alpha = alpha / alpha.sum()
        return z, alpha, G @ alpha

    def _eigen_mixture(self, M, F):
        return self._mixture(M, F)[2]

    def _dual_mixture(self, F):
        Z = 0.5 * (self.dual + self.dual.T)
        ev, V = np.linalg.eigh(Z)
        R = V * np.sqrt(np.maximum(ev, 0.0))                 # Z = R R^T
        norm = float(np.sum((self.s[:, None] * R[:self.p]) ** 2))   # tr(D^2 Z_pp)
        if norm <= 0:
            return None
        K, r, n = F.shape
        return np.sum((F.reshape(K * r, n) @ R).reshape(K, -1) ** 2, axis=1) / norm

    def sensitivities(self, M, F):
        r"""Mixtures :math:`g_i` with :math:`\lambda_{\min}(S(M')) \le \max_i g_i` for every design.

        From the near-smallest eigen-directions :math:`z_k` of M,
        :math:`g_i = \sum_k \alpha_k \|F_i z_k\|^2` with :math:`\alpha` on the simplex
        minimising :math:`\max_i g_i` (a small linear programme); or, with a PSD
        matrix Z (:meth:`with_dual`), :math:`g_i = \mathrm{tr}(F_i Z F_i^T) /
        \mathrm{tr}(\mathrm{diag}(s_\pi^2) Z_{\pi\pi})`; whichever bound is smaller.
        """
        if self.dual_only:
            g = self._dual_mixture(np.asarray(F, dtype=float))
            if g is not None:
                return g
        g = self._eigen_mixture(M, F)
        if self.dual is not None:
            g2 = self._dual_mixture(F)
            if g2 is not None and np.max(g2) < np.max(g):
                g = g2
        return g

    def efficiency(self, M, F):
        r"""Lower bound :math:`\lambda_{\min}(S) / \max_i g_i` (see :meth:`sensitivities`).

        For PSD :math:`Z` and any design, :math:`M' - \lambda'_{\min} E \succeq 0` with
        :math:`E = \mathrm{diag}(s_\pi^2, 0)` gives
        :math:`\lambda'_{\min} \le \mathrm{tr}(Z M') / \mathrm{tr}(Z E) \le \max_i g_i`.
        """
        g = self.sensitivities(M, F)
        lam = self.reference(M)
        bound = float(np.max(g))
        return min(1.0, lam / bound) if bound > 0 and np.isfinite(lam) else 0.0


def make_criterion(name, *, n_parameters, scale, J0=None, n_test_poses=1):
    r"""The criterion ``name`` in column-scaled coordinates :math:`\tilde x = x / s`.

    Parameters
    ----------
    name : {"test-pose", "D", "A", "E"}
    n_parameters : int
        Robot parameters first in x; the rest (stations, tool points) are nuisance.
    scale : array, shape (n,)
        Column scale s: :math:`\tilde F = F\,\mathrm{diag}(s)`.
    J0 : array, shape (3 n_test_poses, n), [mm per unit]
        Test-pose rows (needed for ``test-pose``).
    n_test_poses : int
    """
    scale = np.asarray(scale, dtype=float)
    p = int(n_parameters)
    if name == "test-pose":
        C = scale[:, None] * np.asarray(J0, dtype=float).T / np.sqrt(n_test_poses)
        return LCriterion(C, "test-pose")
    if name == "A":
        C = np.zeros((scale.size, p))
        C[np.arange(p), np.arange(p)] = scale[:p]
        return LCriterion(C, "A")
    if name == "D":
        return DCriterion(p, log_scale=2.0 * float(np.sum(np.log(scale[:p]))))
    if name == "E":
        return ECriterion(p, parameter_scale=scale[:p])
    raise ValueError(f"unknown criterion {name!r}; expected one of {', '.join(CRITERIA)}")
