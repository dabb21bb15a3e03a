r"""Sampling-based intervals: a parametric bootstrap (the paper's Gibbs-sampling column of Table 8).

.. math::
    y^{(k)}_r = y_r(\hat x) + s\,\Sigma_r^{1/2} g^{(k)}_r,\quad g \sim N(0, I), \qquad
    \hat x^{(k)} = \arg\min \sum_r \|L_r (y^{(k)}_r - y_r(x))\|^2

Each synthetic data set is refitted from :math:`\hat x` (bounds included); the
95 % interval is the basic bootstrap interval
:math:`[\hat x - q_{0.975}(\delta),\ \hat x - q_{0.025}(\delta)]` of the
differences :math:`\delta = \hat x^{(k)} - \hat x` (stations: the small
rotation in the tracker frame).
"""

from dataclasses import dataclass

import numpy as np

from .least_squares import solve_joint

__all__ = ["SamplingResult", "parametric_bootstrap"]


@dataclass(eq=False)
class SamplingResult:
    """Bootstrap differences and the intervals they give.

    Attributes
    ----------
    differences : array, shape (n_samples, n_x)
        :math:`\\hat x^{(k)} - \\hat x` [mm, deg].
    std : array, shape (n_x,)
    ci95 : array, shape (n_x, 2)
        Basic bootstrap interval of each entry of the estimate.
    n_samples : int
    n_failed : int
        Refits that did not converge (kept).
    """

    differences: np.ndarray
    std: np.ndarray
    ci95: np.ndarray
    n_samples: int
    n_failed: int = 0
    method: str = "parametric bootstrap"

    @property
    def half_width(self):
        return 0.5 * (self.ci95[:, 1] - self.ci95[:, 0])


def parametric_bootstrap(result, n_samples, rng, *, qp_solver="clarabel", tolerance=1e-10,
                         max_iterations=30, progress=None):
    """Bootstrap intervals for an :class:`~identify.result.IdentificationResult`.

    Parameters
    ----------
    result : IdentificationResult
    n_samples : int
    rng : numpy.random.Generator
    progress : model.progress.Progress, optional
        Told the number of samples done (shown on a terminal).
    """
    problem, estimate = result.problem, result.state
    n_rows = problem.n_rows
    y_fit = problem.predict(estimate)
    s = np.sqrt(result.chi2_dof)
    if problem.whitening is None:
        root = None
    else:
        root = np.linalg.inv(problem.whitening)          # Sigma_r^(1/2), (n_rows, 3, 3)
    differences = np.zeros((n_samples, problem.unknowns.size))
    failed = 0
    for k in range(n_samples):
        g = rng.normal(size=(n_rows, 3))
        noise = s * (g if root is None else np.einsum("rab,rb->ra", root, g))
        sample = problem.with_observations(y_fit + noise)
        refit, report, _, _ = solve_joint(sample, estimate, max_iterations=max_iterations,
                                          tolerance=tolerance, qp_solver=qp_solver)
        failed += int(not report.converged)
        differences[k] = sample.difference(refit, estimate)
        if progress is not None:
            progress.update(k + 1)
    if progress is not None:
        progress.close()
    lo, hi = np.quantile(differences, [0.025, 0.975], axis=0)
    x = result.estimate
    ci95 = np.stack([x - hi, x - lo], axis=1)
    return SamplingResult(differences, differences.std(axis=0, ddof=1) if n_samples > 1 else
                          np.zeros(x.size), ci95, int(n_samples), failed)
