"""The :class:`IdentificationResult`: what an identification found and how well it is known."""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["IdentificationResult"]


@dataclass(eq=False)
class IdentificationResult:
    """Outcome of :func:`identify.identify`.

    Attributes
    ----------
    robot : Robot
        The nominal robot.
    unknowns : model.unknowns.Unknowns
        Layout of x.
    estimate : array, shape (n_x,)
        x at the optimum: robot parameter DEVIATIONS [mm, deg]; per station its
        translation [mm] and rotation vector [deg]; tool point coordinates [mm in F].
    deviations : dict str -> float
        Deviation [mm or deg] of every robot parameter (fixed ones 0.0), model order.
    tool_points : array, shape (n_points, 3), [mm in F]
    tcp : array, shape (3,), [mm in F]
        The nominal TCP moved with the reference points (SPEC, The TCP).
    station_poses : dict str -> (R array (3, 3), t array (3,) [mm])
        Base-to-tracker transform ``y = t + R p`` of every station.
    covariance : array, shape (n_x, n_x), [mm², mm·deg, deg²]
        A-posteriori covariance; station rotations as small rotations in the
        tracker frame [deg]; zero rows and columns for unknowns on a bound.
    std : array, shape (n_x,)
    ci95 : array, shape (n_x, 2)
        95 % Student-t interval of each entry of ``estimate``.
    sigma : float, [mm]
        Isotropic-equivalent noise estimated from the residuals.
    chi2_dof : float
        Weighted sum of squares over the degrees of freedom.
    dof : int
        3 n_rows - number of free unknowns.
    at_bound : set of str
        Parameters that end on a bound (held there in the covariance).
    cost : float
        Weighted sum of squares at the optimum.
    iterations : int
        Gauss-Newton iterations (two-step: step-2 steps, each after its step 1).
    converged : bool
    method : str
        ``"joint"`` or ``"two-step"``.
    residuals : dict str -> ResidualAnalysis
        ``"before"`` (nominal robot, best-fit stations and tool points) and ``"after"``;
        without ``"before"`` when identified with ``before=False``, empty with
        ``residual_analysis=False``.
    before_iterations : int
        Iterations of the "before" fit (0 when skipped).
    step_iterations : tuple (int, int)
        Two-step: Gauss-Newton iterations of all step 1s, accepted step-2 steps.
    condition : float
        Condition number of the column-scaled Jacobian over the free unknowns.
    correlated : list of (str, str, float)
        Pairs of unknowns with |correlation| > 0.95.
    warnings : list of str
    sampling : SamplingResult or None
    options : IdentifyOptions or None
        The settings of the fit (:mod:`identify.options`).
    plausibility : Plausibility or None
        The plausibility checks (:mod:`identify.plausibility`); ``plausible``
        is False only when the options accepted an implausible fit.
    outliers : list of dict
        SPEC's ``outliers`` entries (:meth:`identify.outliers.OutlierSearch.entries`).
    outlier_search : OutlierSearch or None
    cross_validation : CrossValidation or None
        ``--cv K`` (:mod:`identify.cross_validation`), set by the command.
    registration_suspect : bool
        With the base known, the data do not look registered to the base frame (a warning says so).
    """

    robot: object
    unknowns: object
    estimate: np.ndarray
    deviations: dict
    tool_points: np.ndarray
    tcp: np.ndarray
    station_poses: dict
    covariance: np.ndarray
    std: np.ndarray
    ci95: np.ndarray
    sigma: float
    chi2_dof: float
    dof: int
    at_bound: set
    cost: float
    iterations: int
    converged: bool
    method: str
    residuals: dict
    before_iterations: int = 0
    step_iterations: tuple = (0, 0)
    condition: float = 1.0
    correlated: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    sampling: object = None
    t95: float = np.nan
    known: tuple = ()
    fix: tuple = ()
    bounds: dict = field(default_factory=dict)
    tracker_noise: tuple | None = None
    state: object = field(default=None, repr=False)
    problem: object = field(default=None, repr=False)
    options: object = None
    plausibility: object = None
    outliers: list = field(default_factory=list)
    outlier_search: object = field(default=None, repr=False)
    registration_suspect: bool = False
    cross_validation: object = None

    @property
    def names(self):
        """Names of the entries of x."""
        return self.unknowns.names

    def index(self, name):
        return self.unknowns.index(name)

    def std_of(self, name):
        """Std of one unknown by name [mm or deg]."""
        return float(self.std[self.index(name)])

    def identified_robot(self):
        """The robot with the identified deviations, tool points and moved TCP."""
        return self.robot.calibrated(self.deviations, self.tool_points)

    def deviation_vector(self):
        """Deviations of all robot parameters as an array in model order [mm or deg]."""
        return self.robot.deviation_vector(self.deviations)
