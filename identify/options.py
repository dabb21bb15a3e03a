"""``IdentifyOptions``: every setting of :func:`identify.identify` in one frozen dataclass.

Built once (by the command line from its flags, by a library user in code),
passed whole, printed in reports (:meth:`IdentifyOptions.as_dict`)::

    options = IdentifyOptions(known=("tool",), tracker_noise=(0.015, 0.005, 2.0))
    result = identify(robot, measurements, options)
    refit = identify(robot, other, options.replace(fix=("px1",)))

``identify(robot, measurements, **overrides)`` keeps working: the keywords
are the field names below, applied on top of ``options`` (or the defaults).
To add a setting, add a field with its default and its line in the
docstring; nothing else has to change.
"""

from dataclasses import dataclass, fields, replace
from types import MappingProxyType

from model.errors import UserError
from model.identifiability import RANK_RTOL

__all__ = ["IdentifyOptions", "METHODS"]

METHODS = ("joint", "two-step")


@dataclass(frozen=True)
class IdentifyOptions:
    r"""Settings of one identification (SPEC: ``python -m identify`` flags).

    Attributes
    ----------
    known : tuple of str or None
        Groups treated as known (``"base"``: the stations are the robot base
        frame; ``"tool"``: nominal tool points); None: the robot file's.
        A string such as ``"base,tool"`` is parsed.
    fix : tuple of str
        Parameters held at nominal (a single name may be given as a string).
    bounds : mapping name -> (lo, hi) or None
        Bounds on deviations [mm or deg], overriding the robot file's.
    method : ``"joint"`` or ``"two-step"``
    qp_solver : str
        qpsolvers backend for bounded steps (used only when a bound is active).
    tracker_noise : (A [mm], B [mm], C [µm per m]) or None
        Per-point covariance (radial / transverse); None: isotropic.
    max_iterations : int or None
        None: 100 (Gauss-Newton iterations; two-step: step-2 steps).
    tolerance : float
        Converged when the Gauss-Newton step predicts a relative cost reduction below it.
    sampling : int
        Parametric bootstrap with this many samples (0: none).
    rank_rtol : float
        Singular values of the column-scaled Jacobian below ``rank_rtol`` times
        the largest count as zero (unidentifiable).
    condition_warning : float
        Warn when that Jacobian's condition number exceeds this.
    correlation_threshold : float
        Warn about pairs of robot parameters correlated beyond this.
    registration_sigma : float, [mm]
    registration_ratio : float
        With the base known, warn that the data do not look registered to the
        robot base frame when ``sigma`` exceeds ``registration_sigma`` and a free
        rigid station fits the nominal robot ``registration_ratio`` times better (RMS).
    before : bool
        Fit the "before" model (nominal robot, best-fit stations and tool
        points) and start the full fit from it; without it ``residuals`` has
        no ``"before"`` (for Monte-Carlo loops that only need the estimates).
    residual_analysis : bool
        Analyse the residuals (``residuals["before"]``, ``residuals["after"]``).
    accept_implausible : bool
        Keep a data set or a fit that fails the plausibility checks
        (:mod:`identify.plausibility`: length scale, convergence, deviations
        against the robot file's ``plausible`` limits), with a warning and
        ``plausibility.plausible = False``; otherwise it is an
        :class:`~identify.plausibility.ImplausibleError`.
    noise_warning_ratio : float
        Warn (pointing to ``python -m identify compare``) when sigma exceeds
        this many times a typical tracker's 0.01 mm, or chi2/dof its square
        under ``tracker_noise``.
    outliers : ``"exclude"``, ``"detect"`` or ``"off"``
        Gross errors found (:mod:`identify.outliers`) and removed before the
        final fit, only listed, or not looked for.
    outlier_alpha : float
        Probability that a clean data set has any point or config flagged.
    exclude : tuple of (config id, point or None)
        Rows left out by the user (``--exclude C1,C7:2``; a string is parsed).
    max_outlier_fraction : float
        More outliers than this fraction of the points (and than the points of one
        config): :class:`~model.errors.OutlierError`.
    """

    known: tuple | None = None
    fix: tuple = ()
    bounds: object = None
    method: str = "joint"
    qp_solver: str = "clarabel"
    tracker_noise: tuple | None = None
    max_iterations: int | None = None
    tolerance: float = 1e-10
    sampling: int = 0
    rank_rtol: float = RANK_RTOL
    condition_warning: float = 1e4
    correlation_threshold: float = 0.95
    registration_sigma: float = 1.0
    registration_ratio: float = 10.0
    before: bool = True
    residual_analysis: bool = True
    accept_implausible: bool = False
    noise_warning_ratio: float = 8.0
    outliers: str = "exclude"
    outlier_alpha: float = 0.01
    exclude: tuple = ()
    max_outlier_fraction: float = 0.05

    def __post_init__(self):
        from model.unknowns import parse_known

        from .noise import check_tracker_noise
        from .outliers import OUTLIER_MODES, parse_exclusions

        def put(name, value):
            object.__setattr__(self, name, value)

        if isinstance(self.known, str):
            put("known", parse_known(self.known))
        elif self.known is not None:
            put("known", tuple(self.known))
        put("fix", (self.fix,) if isinstance(self.fix, str) else tuple(self.fix))
        if self.bounds is not None:
            put("bounds", MappingProxyType({str(k): tuple(v) for k, v in dict(self.bounds).items()}))
        if self.method not in METHODS:
            raise UserError(f"--method {self.method!r}: expected one of {', '.join(METHODS)}")
        if self.tracker_noise is not None:
            put("tracker_noise", check_tracker_noise(self.tracker_noise))
        if self.outliers not in OUTLIER_MODES:
            raise UserError(f"--outliers {self.outliers!r}: expected one of {', '.join(OUTLIER_MODES)}")
        if not 0.0 < self.outlier_alpha < 1.0:
            raise UserError(f"--outlier-alpha {self.outlier_alpha!r}: expected a probability in (0, 1), "
                            "e.g. 0.01")
        put("exclude", parse_exclusions(self.exclude) if isinstance(self.exclude, str)
            else tuple((str(c), None if p is None else int(p)) for c, p in self.exclude))
        if int(self.sampling) != self.sampling or self.sampling < 0:
            raise UserError(f"--sampling {self.sampling}: expected a number of samples >= 0")
        from model.ranges import MIN_SAMPLES

        if 0 < self.sampling < MIN_SAMPLES:
            raise UserError(f"--sampling {self.sampling}: a 95 % interval from fewer than {MIN_SAMPLES} samples has "
                            f"no sample beyond its ends (1 sample gives a zero-width interval); give 0 or at least "
                            f"{MIN_SAMPLES}")

    def replace(self, **changes):
        """A copy with some fields changed; an unknown name is a :class:`TypeError` naming it."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise TypeError(f"IdentifyOptions has no setting {', '.join(map(repr, unknown))}; "
                            f"settings: {', '.join(f.name for f in fields(self))}")
        return replace(self, **changes) if changes else self

    @property
    def iteration_limit(self):
        """``max_iterations``, or the default 100."""
        if self.max_iterations is not None:
            return int(self.max_iterations)
        return 100

    def as_dict(self):
        """Plain values (lists, dicts) for a report."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["bounds"] = None if self.bounds is None else {k: list(v) for k, v in self.bounds.items()}
        for key in ("known", "fix", "tracker_noise"):
            if out[key] is not None:
                out[key] = list(out[key])
        out["exclude"] = [c if p is None else f"{c}:{p}" for c, p in self.exclude]
        return out
