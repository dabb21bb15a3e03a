r"""K-fold cross-validation by pose: the measurement error at poses the robot was not calibrated on.

.. math::
    e_r = y_r - \hat y^{(-f(r))}_r, \qquad
    \mathrm{rms} = \sqrt{\tfrac{1}{n}\textstyle\sum_r |e_r|^2}, \quad \max_r |e_r|

where :math:`\hat y^{(-f)}` is the prediction of the fit without fold f (robot,
stations and tool points identified on the other folds). It includes the
measurement noise: it estimates what a new measurement at a new pose would
differ from the calibrated model's prediction, not the TCP error after
compensation.

Folds are made of *poses*: configs whose joints agree within 0.01 deg (real
repeats differ by encoder noise), or that share a ``pose`` column value, are
one pose and stay in one fold. Folds are stratified by station: the poses of
each station (the station of most of their rows) are dealt to the folds in
turn, in an order drawn from ``seed``, so every station is in every training set.

Library use (also ``identify compare``)::

    folds = build_folds(measurements, k=5)
    cv = cross_validate(robot, measurements, folds, options)
    cv.distance_rms, cv.distance_max          # mm
"""

from dataclasses import dataclass

import numpy as np

from model.errors import IdentifiabilityError, UserError

__all__ = ["CrossValidation", "CrossValidationError", "pose_groups", "build_folds", "cross_validate",
           "REPEAT_TOLERANCE_DEG"]

#: Configs whose joints all agree within this [deg or mm] are repeats of one pose.
REPEAT_TOLERANCE_DEG = 0.01


class CrossValidationError(UserError):
    """A K that cannot be cross-validated (too few poses, a training fold that identifies nothing)."""


def pose_groups(measurements, tolerance=REPEAT_TOLERANCE_DEG):
    """Pose index of every config: shared ``pose`` values, else joints within ``tolerance`` of each other.

    Parameters
    ----------
    measurements : Measurements
    tolerance : float, [deg or mm]
        Largest joint difference between two repeats (transitively: a chain of
        close configs is one pose).

    Returns
    -------
    array of int, shape (n_configs,)
        0-based pose of each config, numbered in order of first appearance.
    """
    m = measurements
    if m.pose_ids is not None:
        first = {}
        return np.array([first.setdefault(p, len(first)) for p in m.pose_ids], dtype=int)
    q = np.asarray(m.q, dtype=float)
    n = q.shape[0]
    parent = np.arange(n)

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    order = np.lexsort(q.T[::-1])            # sorted by q1, then q2, ...: repeats are neighbours in q1
    for a_pos, a in enumerate(order):
        for b in order[a_pos + 1:]:
            if q[b, 0] - q[a, 0] > tolerance:
                break
            if np.all(np.abs(q[b] - q[a]) <= tolerance):
                parent[root(b)] = root(a)
    roots = np.array([root(i) for i in range(n)])
    first = {}
    return np.array([first.setdefault(r, len(first)) for r in roots], dtype=int)


def build_folds(measurements, k, *, seed=0, groups=None):
    """Fold (0..k-1) of every config: by pose, stratified by station (module docstring).

    Parameters
    ----------
    measurements : Measurements
    k : int
        Number of folds, 2 <= k <= number of poses.
    seed : int
        Order in which each station's poses are dealt.
    groups : array of int, shape (n_configs,), optional
        Pose of each config (default :func:`pose_groups`).

    Returns
    -------
    array of int, shape (n_configs,)
        Fold of each config (-1 for a config without rows).

    Raises
    ------
    CrossValidationError
        k < 2 or more folds than poses.
    """
    m = measurements
    groups = pose_groups(m) if groups is None else np.asarray(groups, dtype=int)
    has_rows = np.bincount(m.config, minlength=m.n_configs) > 0
    poses = np.unique(groups[has_rows])
    k = int(k)
    if k < 2:
        raise CrossValidationError(f"--cv {k}: need at least 2 folds")
    if k > poses.size:
        how = ("configs sharing a pose column value count once" if m.pose_ids is not None
               else f"repeats within {REPEAT_TOLERANCE_DEG} deg count once")
        raise CrossValidationError(f"--cv {k}: {m.source} has only {poses.size} distinct poses ({how}); "
                                   f"use --cv {poses.size} or fewer")
    # station of a pose: the one with most of its rows
    row_pose = groups[m.config]
    votes = np.zeros((groups.max() + 1, len(m.station_ids)), dtype=int)
    np.add.at(votes, (row_pose, m.station), 1)
    pose_station = votes.argmax(axis=1)
    rng = np.random.default_rng(seed)
    fold_of_pose = np.full(groups.max() + 1, -1)
    start = 0
    for s in range(len(m.station_ids)):
        mine = poses[pose_station[poses] == s]
        mine = mine[rng.permutation(mine.size)]
        fold_of_pose[mine] = (start + np.arange(mine.size)) % k
        start = (start + mine.size) % k          # the next station continues where this one stopped
    folds = fold_of_pose[groups]
    folds[~has_rows] = -1
    return folds


@dataclass(frozen=True, eq=False)
class CrossValidation:
    """Held-out residuals of a K-fold cross-validation.

    Attributes
    ----------
    residuals : array, shape (n_rows, 3), [mm]
        Each row's residual from the fit without its fold.
    folds : array of int, shape (n_configs,)
    k : int
    distance_rms, distance_max : float, [mm]
    coordinate_rms, coordinate_max : float, [mm]
    """

    residuals: np.ndarray
    folds: np.ndarray
    k: int
    distance_rms: float
    distance_max: float
    coordinate_rms: float
    coordinate_max: float

    def as_dict(self):
        """``residuals.cv`` of result.json."""
        return {"folds": int(self.k), "distance": {"rms": self.distance_rms, "max": self.distance_max},
                "coordinate": {"rms": self.coordinate_rms, "max": self.coordinate_max}}


def predict(result, measurements):
    """Predicted tracker coordinates of ``measurements``' rows by an identification [mm], shape (n_rows, 3)."""
    m = measurements
    p = result.robot.positions(m.q, result.deviation_vector(), points=result.tool_points)[m.config, m.point - 1]
    R = np.stack([result.station_poses[sid][0] for sid in m.station_ids])[m.station]
    t = np.stack([result.station_poses[sid][1] for sid in m.station_ids])[m.station]
    return t + np.einsum("rab,rb->ra", R, p)


def _train_options(options):
    from .options import IdentifyOptions

    options = IdentifyOptions() if options is None else options
    return options.replace(before=False, residual_analysis=False, sampling=0, exclude=())


def _fold_fits(robot, measurements, folds, k, options):
    from .identification import identify

    for f in range(k):
        train = folds[measurements.config] != f
        yield f, train, identify(robot, measurements.select(train), options)


def _working_k(robot, measurements, k, options, seed):
    """Smallest K' > k whose training folds are all identifiable (0 when none up to the number of poses).

    More folds mean larger training sets, so the K that work are those from K' up to the number of poses.
    """
    n_poses = np.unique(pose_groups(measurements)[np.unique(measurements.config)]).size
    for k_try in range(k + 1, n_poses + 1):
        folds = build_folds(measurements, k_try, seed=seed)
        try:
            for _ in _fold_fits(robot, measurements, folds, k_try, options):
                pass
        except IdentifiabilityError:
            continue
        return k_try
    return 0


def cross_validate(robot, measurements, k, options=None, *, seed=0, folds=None, progress=None):
    r"""K-fold cross-validation by pose (module docstring).

    Parameters
    ----------
    robot : Robot
    measurements : Measurements
    k : int
        Number of folds.
    options : IdentifyOptions, optional
        Settings of each training fit ("before", residual analysis and sampling off;
        outliers as given: pass ``outliers="off"`` for data already cleaned).
    seed : int
        For :func:`build_folds`.
    folds : array of int, shape (n_configs,), optional
        Folds from :func:`build_folds` (or the caller's).
    progress : model.progress.Progress, optional
        Told the number of training fits done (shown on a terminal).

    Returns
    -------
    CrossValidation

    Raises
    ------
    CrossValidationError
        More folds than poses, or a training fold that cannot identify the
        unknowns (the message gives the K that work: more folds, larger training sets).
    """
    m = measurements
    folds = build_folds(m, k, seed=seed) if folds is None else np.asarray(folds, dtype=int)
    options = _train_options(options)
    residuals = np.full((m.n_rows, 3), np.nan)
    try:
        for done, (f, train, fit) in enumerate(_fold_fits(robot, m, folds, k, options), 1):
            test = ~train
            held = m.select(test)
            residuals[test] = held.xyz - predict(fit, held)
            if progress is not None:
                progress.update(done)
    except IdentifiabilityError as e:
        n_poses = np.unique(pose_groups(m)[np.unique(m.config)]).size
        smallest = _working_k(robot, m, k, options, seed)
        hint = (f"--cv {smallest} to {n_poses} work (the largest, {n_poses}, leaves one pose out)" if smallest
                else f"no K works, not even {n_poses} (one pose left out): too few poses, or a station "
                     "or tool point seen at a single pose")
        raise CrossValidationError(f"--cv {k}: a training fold (the data without one fold's poses) cannot "
                                   f"identify all unknowns ({e}); {hint}") from None
    d2 = np.einsum("ri,ri->r", residuals, residuals)
    return CrossValidation(residuals, folds, int(k), float(np.sqrt(d2.mean())), float(np.sqrt(d2.max())),
                           float(np.sqrt(np.mean(residuals ** 2))), float(np.abs(residuals).max()))
