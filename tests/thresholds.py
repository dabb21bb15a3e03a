"""Thresholds of the statistical tests, derived from the sample size and a false-failure rate.

Every statistical test of the suite fails a correct implementation with probability at most
``ALPHA`` (family-wise when it checks several quantities: Bonferroni).
"""

import numpy as np
from scipy import stats

ALPHA = 1e-3


def max_abs_z(k, dof=None, alpha=ALPHA):
    """Bound on max |z| over k statistics, each N(0, 1) (or Student t(dof)), family-wise alpha."""
    p = 1 - alpha / (2 * k)
    return float(stats.norm.ppf(p) if dof is None else stats.t.ppf(p, dof))


def rms_standard_error(errors):
    """Delta-method standard error [mm] of a Monte-Carlo RMS from its trials' own spread.

    ``errors``: (T, n_test_poses) compensated TCP errors [mm], NaN for failed trials; the RMS is
    that of the per-trial mean squares.
    """
    e2 = np.mean(np.asarray(errors) ** 2, axis=1)
    e2 = e2[np.isfinite(e2)]
    return float(e2.std(ddof=1) / np.sqrt(e2.size) / (2 * np.sqrt(e2.mean())))


def chi2_interval(dof, k=1, alpha=ALPHA):
    """Two-sided interval of a chi2(dof) statistic, family-wise alpha over k of them."""
    lo, hi = stats.chi2.ppf([alpha / (2 * k), 1 - alpha / (2 * k)], dof)
    return float(lo), float(hi)


def std_ratio_interval(n, k=1, alpha=ALPHA):
    """Interval of s / sigma for the sample std s of n normal values, family-wise over k."""
    lo, hi = chi2_interval(n - 1, k, alpha)
    return float(np.sqrt(lo / (n - 1))), float(np.sqrt(hi / (n - 1)))
