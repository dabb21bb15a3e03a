r"""How well the unknowns are known: a-posteriori covariance, std and Student-t intervals.

.. math::
    s^2 = \frac{\sum_r |L_r e_r|^2}{\nu}, \quad \nu = 3 n_{rows} - n_{free}, \qquad
    \mathrm{cov}(\hat x) = s^2\, (H^T W H)^{-1} = s^2\, D^{-1} (\tilde H^T \tilde H)^{-1} D^{-1}

(eqs. 27 and 29 with the noise scale estimated from the residuals), :math:`\tilde H`
the column-scaled whitened Jacobian (its normal matrix has unit diagonal, and
its condition number is that of the data). Unknowns held on a
bound are treated as fixed: zero rows and columns, not counted in
:math:`n_{free}`. The 95 % interval is :math:`\hat x \pm t_{0.975,\nu}\,\sigma_x`.

``sigma`` is the isotropic-equivalent noise [mm]: :math:`s` times the RMS
per-coordinate std of the weight model (1 mm for the isotropic default, so
there :math:`\sigma = s`); ``chi2_dof`` is :math:`s^2` (mm² with the isotropic
default's unit weights, dimensionless with ``--tracker-noise``).
"""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Uncertainty", "posterior", "student_t_quantile", "correlation_matrix"]


@dataclass
class Uncertainty:
    """A-posteriori uncertainty of x.

    Attributes
    ----------
    covariance : array, shape (n_x, n_x), [mm², mm·deg, deg²]
    std : array, shape (n_x,)
    half_width : array, shape (n_x,)
        Half width of the 95 % Student-t interval.
    dof : int
    chi2_dof : float
    sigma : float, [mm]
    t95 : float
    condition : float
        Condition number of the column-scaled Jacobian over the free unknowns.
    correlated : list of (str, str, float)
        Pairs of free unknowns with |correlation| above the threshold.
    """

    covariance: np.ndarray
    std: np.ndarray
    half_width: np.ndarray
    dof: int
    chi2_dof: float
    sigma: float
    t95: float
    condition: float
    correlated: list = field(default_factory=list)

    def correlation(self):
        """Correlation matrix (zero rows/columns for fixed unknowns)."""
        return correlation_matrix(self.covariance)


def correlation_matrix(covariance):
    r"""Correlation matrix :math:`C_{ij} / \sqrt{C_{ii} C_{jj}}` of a covariance; zero rows and
    columns where the variance is zero (fixed unknowns, or held on a bound)."""
    C = np.asarray(covariance, dtype=float)
    std = np.sqrt(np.clip(np.diag(C), 0.0, None))
    s = np.where(std > 0, std, 1.0)
    R = C / np.outer(s, s)
    R[std == 0, :] = 0.0
    R[:, std == 0] = 0.0
    return R


def student_t_quantile(dof, p=0.975):
    """Quantile of Student's t with ``dof`` degrees of freedom."""
    from scipy.special import stdtrit

    return float(stdtrit(dof, p))


def posterior(H, cost, free, names, *, variance_scale=1.0, correlation_threshold=0.95, N=None):
    """Uncertainty of x from the whitened Jacobian at the optimum.

    Parameters
    ----------
    H : array, shape (n_obs, n_x)
        Whitened Jacobian at the estimate.
    cost : float
        Whitened sum of squares at the estimate.
    free : array of bool, shape (n_x,)
        Unknowns not held on a bound.
    names : sequence of str, length n_x
    variance_scale : float, [mm²]
        Mean per-coordinate variance of the weight model (1 for unit weights).
    correlation_threshold : float
    N : array, shape (n_x, n_x), optional
        :math:`H^T H` when already computed.
    """
    from .identifiability import rank_report

    n_obs, n_x = H.shape
    free = np.asarray(free, dtype=bool)
    n_free = int(free.sum())
    dof = n_obs - n_free
    chi2_dof = cost / dof if dof > 0 else np.nan
    cov = np.zeros((n_x, n_x))
    condition = 1.0
    if N is None:
        N = np.einsum("ri,rj->ij", H, H)
    if n_free:
        Nf = N[np.ix_(free, free)]
        rep = rank_report(H[:, free], [n for n, f in zip(names, free) if f], N=Nf)
        condition = rep.condition
        scale = np.where(rep.scale > 0, rep.scale, 1.0)
        Ns = Nf / np.outer(scale, scale)
        try:
            L = np.linalg.cholesky(Ns)
            Linv = np.linalg.solve(L, np.eye(n_free))
            cov_s = Linv.T @ Linv
        except np.linalg.LinAlgError:
            condition = np.inf
            cov_s = np.full((n_free, n_free), np.nan)
        cov[np.ix_(free, free)] = chi2_dof * cov_s / np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    t95 = student_t_quantile(dof) if dof > 0 else np.inf
    unc = Uncertainty(cov, std, t95 * std, dof, float(chi2_dof), float(np.sqrt(chi2_dof * variance_scale)),
                      t95, condition)
    C = unc.correlation()
    iu = np.triu_indices(n_x, 1)
    big = np.abs(C[iu]) > correlation_threshold
    unc.correlated = [(names[i], names[j], float(C[i, j])) for i, j in zip(iu[0][big], iu[1][big])]
    return unc
