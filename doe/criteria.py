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
  design with information M among all designs on the candidates F.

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
           "information", "batched_cholesky", "condition_number", "CRITERIA"]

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
    L[~ok] = np.eye(n)
    return L.reshape(shape + (n, n)), ok.reshape(shape)


def _solve_spd(L, B):
    """X = M^-1 B from Cholesky factors L (..., n, n); B (..., n, k)."""
    Y = np.linalg.solve(L, B)
    return np.linalg.solve(np.swapaxes(L, -1, -2), Y)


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

    def efficiency(self, M, F):
        """Lower bound on Phi-efficiency: ``reference(M) / max_i d_i`` (see subclasses)."""
        d = self.sensitivities(M, F)
        dmax = float(np.max(d))
        ref = float(self.reference(M))
        if not np.isfinite(ref) or dmax <= 0:
            return 0.0
        return min(1.0, ref / dmax)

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

    def gradient(self, M):
        Minv = np.linalg.inv(M)
        G = -Minv
        if M.shape[0] > self.p:
            G[self.p:, self.p:] += np.linalg.inv(M[self.p:, self.p:])
        return 0.5 * (G + G.T)

    def reference(self, M):
        return float(self.p)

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

    def __init__(self, n_parameters, parameter_scale=None, eigen_tolerance=0.05, dual=None):
        self.p = int(n_parameters)
        self.s = np.ones(self.p) if parameter_scale is None else np.asarray(parameter_scale, float)
        self.eigen_tolerance = eigen_tolerance
        self.dual = None if dual is None else np.asarray(dual, dtype=float)

    def with_dual(self, Z):
        """The same criterion whose certificate also tries the PSD matrix Z (e.g. an SDP dual)."""
        return ECriterion(self.p, self.s, self.eigen_tolerance, Z)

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

    def _eigen_mixture(self, M, F):
        from scipy.optimize import linprog

        z, lam = self._directions(M)
        K, r, n = F.shape
        G = np.sum((F.reshape(K * r, n) @ z).reshape(K, r, -1) ** 2, axis=1)   # (K, n_dirs)
        if G.shape[1] == 1:
            return G[:, 0]
        # min_{alpha, t} t  s.t.  G alpha <= t, sum alpha = 1, alpha >= 0
        k = G.shape[1]
        res = linprog(np.r_[np.zeros(k), 1.0], A_ub=np.c_[G, -np.ones(K)], b_ub=np.zeros(K),
                      A_eq=np.r_[np.ones(k), 0.0][None, :], b_eq=[1.0],
                      bounds=[(0, None)] * k + [(None, None)], method="highs")
        alpha = res.x[:k] if res.status == 0 else np.eye(k)[0]
        return G @ alpha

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
