r"""Gross errors in tracker data: a robust start, then exact left-out tests of every point and config.

The test. For a fit on the inlier rows S (whitened residual :math:`e`,
whitened Jacobian :math:`H` over the free unknowns, :math:`N = H_S^T H_S`,
:math:`G = H N^{-1/2}`), a block b of rows (one point: 3 rows; one config: all
its points) is judged by its residual *as if it had been left out of the fit*:

.. math::
    \tilde e_A = (I - P_{AA})^{-1} e_A, \quad \tilde e_B = e_B + P_{BA}\,\tilde e_A, \qquad
    \mathrm{cov}(\tilde e) = \sigma^2 (I + P_{bb} + P_{bA} (I - P_{AA})^{-1} P_{Ab}),

:math:`P = G G^T` (leverage), A the block's rows in S, B its rows outside S, and

.. math::
    T_b = \tilde e^T \mathrm{cov}(\tilde e)^{-1} \tilde e \,\sigma^2 / s_{(b)}^2, \qquad
    s_{(b)}^2 = \frac{\mathrm{RSS} - e_A^T (I - P_{AA})^{-1} e_A}{\nu - k_A}

the studentised Mahalanobis distance with the scale of the fit without the
block (:math:`\nu = 3 n_S - n_{free}`). For a linear model with Gaussian noise
:math:`T_b / k_b \sim F(k_b, \nu - k_A)` exactly (:math:`k_b` = 3 per point),
which tends to :math:`\chi^2(k_b)/k_b` for many degrees of freedom. A point is
an outlier when :math:`T_b` exceeds the quantile at :math:`1 - \alpha/(2n)`
(n points), a config when its :math:`T_b` exceeds the quantile at
:math:`1 - \alpha/(2 n_c)` (:math:`n_c` configs of two or more points): the two
Bonferroni families share :math:`\alpha`, so a clean data set of any size is
flagged with probability at most (and close to) :math:`\alpha`. A config with
two or more outlying points is an outlier whole.

Masking. Outliers inflate the scale and pull the fit towards themselves. The
search therefore (1) tests the ordinary fit with the exact test and with a
robust scale (median of the leverage-corrected point distances); only if
either flags anything, (2) starts robustly: iteratively reweighted least
squares with Cauchy weights :math:`w = 1/(1 + u^2/c^2)` on each point's
whitened distance :math:`u` over a median scale, (3) takes every point far
from that fit out, refits on the rest by ordinary least squares and tests
every point and config (the ones taken out as predictions), and repeats with
the set the test gives until it does not change. Only the exact test decides.
"""

from dataclasses import dataclass

import numpy as np

from model.errors import IdentifiabilityError, UserError

__all__ = ["OutlierTest", "OutlierSearch", "block_statistics", "outlier_test", "find_outliers",
           "parse_exclusions", "user_excluded_rows", "OUTLIER_MODES"]

OUTLIER_MODES = ("exclude", "detect", "off")

#: Median of chi-square(3): the robust scale is median(u^2) / CHI2_3_MEDIAN.
CHI2_3_MEDIAN = 2.365973884375338
#: Cauchy constant for 3-vector distances (3 x 2.385^2: 95 % efficiency per coordinate).
CAUCHY_C2 = 3 * 2.385 ** 2
#: Whitened residual scale below which residuals are numerically zero (the solver's floor).
SCALE_FLOOR = 1e-5
#: Leverage eigenvalues of I - P below this: a direction the fit cannot do without (untestable).
LEVERAGE_TOL = 1e-9


def parse_exclusions(text):
    """``"C1,C7:2"`` -> ``(("C1", None), ("C7", 2))``: whole configs or one point of a config."""
    out = []
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        config, point = item, None
        if ":" in item:
            head, tail = item.rsplit(":", 1)
            try:
                point = int(tail)
            except ValueError:
                raise UserError(f"--exclude {item!r}: expected CONFIG or CONFIG:POINT with a point "
                                "index 1, 2, ...") from None
            config = head
        if not config:
            raise UserError(f"--exclude {item!r}: empty config id")
        out.append((config, point))
    return tuple(out)


def user_excluded_rows(measurements, exclusions):
    """Bool mask (n_rows,) of the rows named by ``exclusions`` ((config, point or None), ...)."""
    m = measurements
    mask = np.zeros(m.n_rows, dtype=bool)
    index = {cid: c for c, cid in enumerate(m.config_ids)}
    for config, point in exclusions:
        if config not in index:
            raise UserError(f"--exclude {config}: no config {config!r} in {m.source}")
        rows = m.config == index[config]
        if point is not None:
            rows &= m.point == point
            if not rows.any():
                raise UserError(f"--exclude {config}:{point}: config {config!r} has no point {point} in "
                                f"{m.source}")
        mask |= rows
    return mask


def block_statistics(e, G, inlier, block, slot, n_blocks, size):
    r"""Left-out Mahalanobis distances of blocks of whitened rows (module docstring).

    Parameters
    ----------
    e : array, shape (n_obs,)
        Whitened residuals at the fit on the inlier rows.
    G : array, shape (n_obs, p)
        :math:`H N^{-1/2}` for every row (N from the inlier rows only).
    inlier : array of bool, shape (n_obs,)
    block, slot : array of int, shape (n_obs,)
        Block of each row and its place in the block (unique within a block).
    n_blocks, size : int

    Returns
    -------
    d : array, shape (n_blocks,)
        :math:`\tilde e^T (\mathrm{cov}/\sigma^2)^{-1} \tilde e`.
    dof : array of int, shape (n_blocks,)
        Testable directions :math:`k_b`.
    dof_in : array of int, shape (n_blocks,)
        Testable directions among the block's inlier rows :math:`k_A`.
    rss_in : array, shape (n_blocks,)
        :math:`e_A^T (I - P_{AA})^{-1} e_A`, the fit's cost that the block carries.
    """
    p = G.shape[1]
    Gb = np.zeros((n_blocks, size, p))
    Gb[block, slot] = G
    eb = np.zeros((n_blocks, size))
    eb[block, slot] = e
    present = np.zeros((n_blocks, size), dtype=bool)
    present[block, slot] = True
    a = np.zeros((n_blocks, size), dtype=bool)
    a[block, slot] = inlier
    b = present & ~a
    P = np.einsum("nip,njp->nij", Gb, Gb)
    aa = a[:, :, None] & a[:, None, :]
    K, dropped = _pseudo_inverse(np.eye(size) - P * aa)
    ea = eb * a
    eA = np.einsum("nij,nj->ni", K, ea) * a
    rss_in = np.einsum("ni,ni->n", ea, eA)
    dof_in = a.sum(axis=1) - dropped
    d = rss_in.copy()                               # a block wholly in the fit: e_A^T (I - P_AA)^-1 e_A
    mixed = np.flatnonzero(b.any(axis=1))           # blocks with rows outside the fit: the general form
    if mixed.size:
        Pm, eAm = P[mixed], eA[mixed]
        e_tilde = eAm + b[mixed] * (eb[mixed] + np.einsum("nij,nj->ni", Pm, eAm))
        C = np.eye(size) + Pm + np.einsum("nij,njk,nkl->nil", Pm, K[mixed] * aa[mixed], Pm)
        d[mixed] = np.einsum("ni,ni->n", e_tilde, np.linalg.solve(C, e_tilde[..., None])[..., 0])
    dof = present.sum(axis=1) - dropped
    return d, dof, dof_in, rss_in


def _pseudo_inverse(S):
    """Batched inverse of symmetric PSD blocks, dropping eigenvalues below LEVERAGE_TOL; (inverse, dropped count)."""
    dropped = np.zeros(S.shape[0], dtype=int)
    with np.errstate(all="ignore"):
        try:
            K = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            K = np.full(S.shape, np.nan)
    trace = np.trace(K, axis1=1, axis2=2)
    # lambda_min >= 1 / trace(K): blocks whose bound fails go through the eigen-decomposition
    bad = np.flatnonzero(~(np.isfinite(trace) & (trace > 0) & (trace * LEVERAGE_TOL < 1.0)))
    if bad.size:
        lam, V = np.linalg.eigh(S[bad])
        keep = lam > LEVERAGE_TOL
        K[bad] = np.einsum("nij,nj,nkj->nik", V, np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0), V)
        dropped[bad] = S.shape[1] - keep.sum(axis=1)
    return K, dropped


@dataclass(eq=False)
class OutlierTest:
    """Every point and config tested against one fit (module docstring).

    Attributes
    ----------
    point_statistic, point_threshold : array, shape (n_rows,)
        :math:`T` of each row's point and its quantile (inf: untestable).
    point_flag : array of bool, shape (n_rows,)
    config_statistic, config_threshold : array, shape (n_configs,)
        NaN / inf for configs not tested (fewer than two points).
    config_flag : array of bool, shape (n_configs,)
    flagged_rows : array of bool, shape (n_rows,)
        Outlying points, and every row of an outlying config (or of a config
        with two or more outlying points); never a forced-out row.
    config_rows : array of bool, shape (n_rows,)
        Rows flagged because their config is.
    scale : float
        :math:`s` of the fit (whitened units; mm with isotropic weights).
    dof : int
    suspicious : bool
        Something flagged, or would be over the robust scale (median of the
        fitted points' distances): the masking check that starts the search.
    """

    point_statistic: np.ndarray
    point_threshold: np.ndarray
    point_flag: np.ndarray
    config_statistic: np.ndarray
    config_threshold: np.ndarray
    config_flag: np.ndarray
    flagged_rows: np.ndarray
    config_rows: np.ndarray
    scale: float
    dof: int
    suspicious: bool = False


def _quantile(dfn, dfd, tail):
    """``dfn`` times the F(dfn, dfd) quantile at ``1 - tail`` (inf where untestable)."""
    from scipy.special import fdtri

    dfn = np.asarray(dfn, dtype=float)
    dfd = np.asarray(dfd, dtype=float)
    ok = (dfn >= 1) & (dfd >= 1)
    out = np.full(dfn.shape, np.inf)
    out[ok] = dfn[ok] * fdtri(dfn[ok], dfd[ok], 1.0 - tail)
    return out


def _row_layout(measurements, member):
    """For config blocks: the rank of each member row within its config (member rows only), the largest count."""
    config = measurements.config[member]
    order = np.argsort(config, kind="stable")
    counts = np.bincount(config, minlength=measurements.n_configs)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.empty(config.size, dtype=int)
    rank[order] = np.arange(config.size) - np.repeat(starts, counts)
    return rank, int(counts.max()) if counts.size else 0


def outlier_test(problem, r, H, free, fitted, tested, alpha):
    """Test every point and config against the fit on rows ``fitted`` (module docstring).

    Parameters
    ----------
    problem : IdentificationProblem
        On all rows (``whitening`` without outlier weights).
    r, H : arrays, shapes (3 n_rows,), (3 n_rows, n_x)
        Whitened residual and Jacobian at the fit (rows outside ``fitted`` included).
    free : array of bool, shape (n_x,)
        Unknowns not held on a bound.
    fitted : array of bool, shape (n_rows,)
        Rows in the fit.
    tested : array of bool, shape (n_rows,)
        Rows that may be flagged (not excluded by the user); n for Bonferroni.
    alpha : float
        Probability that a clean data set has any flag.

    Returns
    -------
    OutlierTest

    Raises
    ------
    numpy.linalg.LinAlgError
        The fitted rows cannot identify the free unknowns.
    """
    m = problem.measurements
    n_rows = m.n_rows
    Hf = H[:, free]
    in_obs = np.repeat(fitted, 3)
    N = np.einsum("ri,rj->ij", Hf[in_obs], Hf[in_obs])
    D = np.sqrt(np.clip(np.diag(N), 0.0, None))
    if np.any(D == 0):
        raise np.linalg.LinAlgError("an unknown has no fitted data")
    L = np.linalg.cholesky(N / np.outer(D, D))
    from scipy.linalg import solve_triangular

    G = solve_triangular(L, (Hf / D).T, lower=True, check_finite=False).T
    rss = float(r[in_obs] @ r[in_obs])
    nu = int(in_obs.sum()) - int(free.sum())
    n_tested = int(tested.sum())
    share = 2 if np.any(np.bincount(m.config[tested], minlength=m.n_configs) >= 2) else 1

    # points: block = row, slot = coordinate
    coord = np.tile(np.arange(3), n_rows)
    d, dof, dof_in, rss_in = block_statistics(r, G, in_obs, np.repeat(np.arange(n_rows), 3), coord, n_rows, 3)
    dfd = nu - dof_in
    s2 = np.maximum((rss - rss_in) / np.maximum(dfd, 1), SCALE_FLOOR ** 2)
    point_statistic = d / s2
    point_threshold = _quantile(dof, dfd, alpha / (share * max(n_tested, 1)))
    point_flag = tested & (point_statistic > point_threshold)
    # the masking check: the same distances over a robust scale (median of the fitted points')
    good = fitted & (dof == 3)
    robust_s2 = max(np.median(d[good]) / CHI2_3_MEDIAN if good.any() else rss / max(nu, 1), SCALE_FLOOR ** 2)
    suspicious = bool(np.any(tested & (d / robust_s2 > point_threshold)))

    # configs, on their points not outlying on their own: block = config,
    # slot = 3 * (rank of the row among them) + coordinate
    member = tested & ~point_flag
    config_counts = np.bincount(m.config[member], minlength=m.n_configs)
    n_cfg = max(int(np.sum(np.bincount(m.config[tested], minlength=m.n_configs) >= 2)), 1)
    rank, largest = _row_layout(m, member)
    obs = np.repeat(member, 3)
    cd, cdof, cdof_in, crss_in = block_statistics(r[obs], G[obs], in_obs[obs], np.repeat(m.config[member], 3),
                                                  np.repeat(3 * rank, 3) + coord[:3 * rank.size], m.n_configs,
                                                  3 * max(largest, 1))
    cdfd = nu - cdof_in
    cs2 = np.maximum((rss - crss_in) / np.maximum(cdfd, 1), SCALE_FLOOR ** 2)
    tested_config = config_counts >= 2
    config_statistic = np.where(tested_config, cd / cs2, np.nan)
    config_threshold = np.where(tested_config, _quantile(cdof, cdfd, alpha / (2 * n_cfg)), np.inf)
    config_flag = tested_config & (config_statistic > config_threshold)
    suspicious |= bool(np.any(tested_config & (cd / robust_s2 > config_threshold)))
    points_per_config = np.bincount(m.config[point_flag], minlength=m.n_configs)
    whole = config_flag | (points_per_config >= 2)
    config_rows = whole[m.config] & tested
    flagged = point_flag | config_rows
    return OutlierTest(point_statistic, point_threshold, point_flag, config_statistic, config_threshold,
                       config_flag, flagged, config_rows & ~point_flag, float(np.sqrt(rss / max(nu, 1))), nu,
                       suspicious or bool(flagged.any()))


@dataclass(eq=False)
class OutlierSearch:
    """Outcome of :func:`find_outliers`.

    Attributes
    ----------
    outlier_rows : array of bool, shape (n_rows,)
        Rows found to be gross errors (user-excluded rows not included).
    user_rows : array of bool, shape (n_rows,)
        Rows excluded by the user (``--exclude``).
    test : OutlierTest
        The final test (against the fit without ``outlier_rows | user_rows``).
    residual_mm : array, shape (n_rows,)
        Distance of each row's residual from that fit [mm] (a prediction for rows left out).
    estimate : Estimate
        That fit.
    rounds : int
        Refits after the robust start (0: the ordinary fit was clean).
    robust_start : bool
        Whether the robust start ran.
    """

    outlier_rows: np.ndarray
    user_rows: np.ndarray
    test: OutlierTest
    residual_mm: np.ndarray
    estimate: object
    rounds: int = 0
    robust_start: bool = False
    alpha: float = 0.01
    irls_rounds: int = 0

    def entries(self, measurements, excluded):
        """SPEC's ``outliers`` list: ``{config, point, station, residual_mm, statistic, excluded}``.

        ``excluded`` says whether the found outliers were removed (``--outliers
        exclude``); user exclusions always are. ``level`` says why: ``point``,
        ``config`` (its config as a whole) or ``user``.
        """
        m = measurements
        out = []
        listed = self.outlier_rows | self.user_rows
        for k in np.flatnonzero(listed):
            level = "user" if self.user_rows[k] else ("config" if self.test.config_rows[k] else "point")
            out.append({"config": m.config_ids[m.config[k]], "point": int(m.point[k]),
                        "station": m.station_ids[m.station[k]], "residual_mm": float(self.residual_mm[k]),
                        "statistic": float(self.test.point_statistic[k]),
                        "threshold": float(self.test.point_threshold[k]),
                        "excluded": bool(self.user_rows[k] or excluded), "level": level})
        return out


def _fit_on(problem, estimate, fitted, options, max_iterations):
    from .least_squares import solve_joint

    weighted = problem.with_row_weights(fitted)
    estimate, _, _, _ = solve_joint(weighted, estimate, max_iterations=max_iterations,
                                    tolerance=options.tolerance, qp_solver=options.qp_solver)
    r, H = problem.linearize(estimate)
    return estimate, r, H


def _robust_start(problem, estimate, fitted, free, options, max_rounds=50, weight_tol=1e-3):
    r"""IRLS with Cauchy weights on the whitened point distances; returns (estimate, :math:`u^2/s^2`, rounds).

    Each round: weights :math:`w_r = 1/(1 + u_r^2 / (c^2 s^2))` from the
    current residuals (:math:`s^2` = median :math:`u^2` over the chi-square(3)
    median, corrected for the mean leverage), then one Gauss-Newton step of
    the weighted problem (bounds kept).
    """
    from .least_squares import NormalEquations, build_step, solve_step

    h_mean = min(int(free.sum()) / max(3 * int(fitted.sum()), 1), 0.9)
    columns = np.flatnonzero(free)
    w = fitted.astype(float)
    rounds = 0
    for rounds in range(max_rounds + 1):
        r, H = problem.linearize(estimate)
        e = r.reshape(-1, 3)
        u2 = np.einsum("ri,ri->r", e, e)
        scale2 = max(np.median(u2[fitted]) / (CHI2_3_MEDIAN * (1.0 - h_mean)), SCALE_FLOOR ** 2)
        w_new = np.where(fitted, 1.0 / (1.0 + u2 / (CAUCHY_C2 * scale2)), 0.0)
        if rounds and np.max(np.abs(w_new - w)) < weight_tol or rounds == max_rounds:
            break
        w = w_new
        sw = np.repeat(np.sqrt(w), 3)
        normal = NormalEquations.from_linearization(sw * r, sw[:, None] * H)
        x = problem.x_vector(estimate)
        dx, _ = solve_step(build_step(normal, columns, x, problem.lower, problem.upper), options.qp_solver)
        step = np.zeros(x.size)
        step[columns] = dx
        estimate = problem.retract(estimate, step)
    return estimate, u2 / scale2, rounds


def find_outliers(problem, estimate, free, user_rows, options, *, search=True, max_rounds=10):
    """Gross errors among the rows of ``problem`` (module docstring).

    Parameters
    ----------
    problem : IdentificationProblem
        On all rows, user-excluded ones included.
    estimate : Estimate
        The ordinary fit without the user-excluded rows.
    free : array of bool, shape (n_x,)
        Unknowns not held on a bound at that fit.
    user_rows : array of bool, shape (n_rows,)
        Rows the user excluded: never fitted, never flagged, listed with their statistic.
    options : IdentifyOptions
        ``outlier_alpha``, ``tolerance``, ``qp_solver``, ``max_iterations``.
    search : bool
        False: only test the given fit (``--outliers off`` with ``--exclude``).

    Returns
    -------
    OutlierSearch

    Raises
    ------
    IdentifiabilityError
        The rows left after taking the outliers out cannot identify every unknown.
    """
    from scipy.special import chdtri

    alpha = options.outlier_alpha
    tested = ~user_rows
    fitted = tested.copy()
    r, H = problem.linearize(estimate)
    try:
        test = outlier_test(problem, r, H, free, fitted, tested, alpha)
    except np.linalg.LinAlgError:
        raise IdentifiabilityError(f"{problem.measurements.source}: without the excluded rows the data "
                                   "cannot identify all unknowns", ()) from None
    result = OutlierSearch(np.zeros(problem.n_rows, dtype=bool), user_rows, test,
                           _distances(problem, estimate), estimate, alpha=alpha)
    if not search:
        return result
    if not test.suspicious:
        return result

    # Robust start, then refits on the rows the exact test keeps until they do not change.
    start, u2, irls_rounds = _robust_start(problem, estimate, fitted, free, options)
    far = tested & (u2 > chdtri(3, 1e-3))
    per_config = np.bincount(problem.measurements.config[far], minlength=problem.measurements.n_configs)
    out = tested & (far | (per_config >= 2)[problem.measurements.config])
    seen = []
    current = start
    rounds = 0
    stable = False
    for rounds in range(1, max_rounds + 1):
        kept = tested & ~out
        try:
            current, r, H = _fit_on(problem, current, kept, options, options.iteration_limit)
            test = outlier_test(problem, r, H, free, kept, tested, alpha)
        except np.linalg.LinAlgError:
            raise _unidentifiable(problem, out) from None
        seen.append(out)
        new_out = test.flagged_rows
        if np.array_equal(new_out, out):
            stable = True
            break
        if any(np.array_equal(new_out, s) for s in seen):  # a cycle: keep the larger exclusion
            out = out | new_out
            continue
        out = new_out
    if not stable:   # out of rounds: report the set the last test was made without
        out = seen[-1]
    return OutlierSearch(out, user_rows, test, _distances(problem, current), current, rounds=rounds,
                         robust_start=True, alpha=alpha, irls_rounds=irls_rounds)


def _distances(problem, estimate):
    e = problem.residuals(estimate)
    return np.sqrt(np.einsum("ri,ri->r", e, e))


def _unidentifiable(problem, out):
    m = problem.measurements
    configs = sorted({m.config_ids[c] for c in m.config[out]}, key=m.config_ids.index)
    shown = ", ".join(configs[:8]) + (" ..." if len(configs) > 8 else "")
    return IdentifiabilityError(
        f"{m.source}: {int(out.sum())} point(s) look like gross errors (configs {shown}), and the data "
        "without them cannot identify all unknowns; check those measurements, or run with "
        "--outliers detect (keep them) or --outliers off", ())
