r"""``identify compare``: which robot model do the data support? Fit and cross-validate each.

For each candidate model (the geometric robot, or it with gravity compliance
and/or harmonic joint terms, :mod:`model.nongeometric`): the fit on every
measurement (distance RMS of its residuals) and the K-fold cross-validated
distance RMS by pose (:mod:`identify.cross_validation`: folds never split the
repeats of a pose). The choice is the one-standard-error rule: with
:math:`\bar e_m` the CV RMS of model m and :math:`SE_m = s(e_{m,k}) / \sqrt K`
the standard error from its per-fold RMS :math:`e_{m,k}`, the simplest model
(fewest unknowns, then the order given) with
:math:`\bar e_m \le \bar e_{m^*} + SE_{m^*}`, :math:`m^* = \arg\min \bar e_m`.

A model that some training fold cannot identify (or whose terms the robot
cannot have, such as gravity on a robot whose axes are all vertical) is
skipped with the reason.
"""

from dataclasses import dataclass, field

import numpy as np

from model.errors import IdentifiabilityError, UserError

__all__ = ["ModelSpec", "ModelScore", "ComparisonResult", "DEFAULT_MODELS", "parse_models", "compare_models",
           "one_standard_error_choice"]

DEFAULT_MODELS = ("geometric", "gravity", "harmonic1", "gravity+harmonic1")


@dataclass(frozen=True)
class ModelSpec:
    """A candidate model: its name, the robot with its terms (None: skipped, ``reason`` says why)."""

    name: str
    robot: object
    reason: str | None = None


def parse_models(text, robot):
    """``geometric,gravity,harmonic1,gravity+harmonic1`` -> list of ModelSpec for ``robot``.

    A model is ``geometric`` or ``+``-joined parts: ``gravity`` (compliance of the
    joints whose gravity torque is not identically zero, masses from the robot
    file's ``[nongeometric]`` table, else the lumped unit mass at the wrist) and
    ``harmonicK`` (harmonics of orders 1..K on every revolute joint).
    """
    from model.nongeometric import robot_default_gravity_joints, with_terms

    names = [t.strip() for t in (text.split(",") if isinstance(text, str) else text)]
    if not names or any(not n for n in names) or len(set(names)) != len(names):
        raise UserError(f"--models {text!r}: expected distinct model names such as {','.join(DEFAULT_MODELS)}")
    revolute = [j + 1 for j, t in enumerate(robot.joint_types) if t == "revolute"]
    specs = []
    for name in names:
        gravity, harmonics, reason = (), [], None
        for part in name.split("+"):
            if part == "geometric" and name == "geometric":
                continue
            if part == "gravity":
                gravity = robot_default_gravity_joints(robot)
                if not gravity:
                    reason = (f"no joint of {robot.name} has a gravity torque (every revolute axis is parallel "
                              "to gravity): no gravity model")
            elif part.startswith("harmonic") and part[8:].isdigit() and int(part[8:]) >= 1:
                harmonics += [(j, k) for j in revolute for k in range(1, int(part[8:]) + 1)]
                if not revolute:
                    reason = f"{robot.name} has no revolute joint: no harmonic terms"
            else:
                raise UserError(f"--models: unknown model {name!r}; a model is geometric or parts joined by '+': "
                                "gravity, harmonic1, harmonic2, ...")
        base = robot.replace(nongeometric=None) if robot.nongeometric is None else robot
        specs.append(ModelSpec(name, None if reason else with_terms(base, gravity, sorted(set(harmonics))), reason))
    return specs


@dataclass
class ModelScore:
    """One model's fit and cross-validation (distances [mm]).

    ``skipped`` is the reason when the model was not fitted or cross-validated.
    """

    name: str
    unknowns: int | None = None
    parameters: tuple = ()
    fit_rms: float | None = None
    cv_rms: float | None = None
    cv_max: float | None = None
    cv_se: float | None = None
    fold_rms: tuple = ()
    best: bool = False
    skipped: str | None = None
    robot: object = None
    result: object = None

    def as_dict(self):
        out = {"name": self.name, "unknowns": self.unknowns, "fit_rms": self.fit_rms, "cv_rms": self.cv_rms,
               "cv_max": self.cv_max, "cv_se": self.cv_se, "best": self.best}
        if self.skipped:
            out["skipped"] = self.skipped
        return out


@dataclass
class ComparisonResult:
    """The scores of every model, the folds, and the choice."""

    models: list
    cv_folds: int
    best: str | None
    warnings: list = field(default_factory=list)

    def as_dict(self):
        return {"schema_version": 1, "models": [m.as_dict() for m in self.models], "cv_folds": self.cv_folds,
                "best": self.best, "rule": "one standard error: the simplest model whose CV RMS is within one "
                                          "standard error of the lowest"}

    def best_score(self):
        return next((m for m in self.models if m.best), None)


def one_standard_error_choice(scores):
    """Index of the model chosen by the one-standard-error rule among the scored ones (None: none scored).

    scores : list of ModelScore, in the order given (ties in unknowns go to the earlier one).
    """
    scored = [i for i, s in enumerate(scores) if s.skipped is None and s.cv_rms is not None]
    if not scored:
        return None
    low = min(scored, key=lambda i: scores[i].cv_rms)
    limit = scores[low].cv_rms + scores[low].cv_se
    within = [i for i in scored if scores[i].cv_rms <= limit]
    return min(within, key=lambda i: (scores[i].unknowns, i))


def compare_models(models, measurements, *, folds=6, options=None, seed=0, progress=None):
    """Fit and cross-validate each of ``models`` (list of ModelSpec) on ``measurements``.

    Parameters
    ----------
    folds : int
        K of the K-fold cross-validation by pose.
    options : IdentifyOptions, optional
        Settings of every fit (known groups, fixed parameters, noise model...); outlier
        exclusion is off (every model fits the same points).
    seed : int
        Seed of the fold assignment (the same folds for every model).
    progress : model.progress.Progress, optional
        Told each model as its fit starts and each cross-validation fit (shown on a terminal).

    Returns
    -------
    ComparisonResult
    """
    from .cross_validation import CrossValidationError, build_folds, cross_validate
    from .identification import identify
    from .options import IdentifyOptions

    # Outlier exclusion off: a model that misses a systematic effect (the geometric one under
    # gravity) would see its own residuals as gross errors and each model would fit other data.
    options = (IdentifyOptions() if options is None else options).replace(outliers="off")
    folds_of_config = build_folds(measurements, folds, seed=seed)   # the same folds for every model
    fold_of_row = folds_of_config[measurements.config]
    scores = []
    for number, spec in enumerate(models, 1):
        if progress is not None:
            progress.stage(f"model {spec.name} ({number} of {len(models)})")
        score = ModelScore(spec.name, robot=spec.robot)
        scores.append(score)
        if spec.robot is None:
            score.skipped = spec.reason
            continue
        fix = tuple(n for n in options.fix if n in spec.robot.parameter_names)
        model_options = options.replace(fix=fix)
        try:
            result = identify(spec.robot, measurements, model_options.replace(before=False))
        except IdentifiabilityError as e:
            score.skipped = f"not identifiable from all the measurements: {e}"
            continue
        score.result = result
        score.unknowns = result.unknowns.size
        score.parameters = result.unknowns.parameter_names
        score.fit_rms = float(result.residuals["after"].overall.distance_rms)
        try:
            cv = cross_validate(spec.robot, measurements, folds, model_options, folds=folds_of_config,
                                progress=progress)
        except (CrossValidationError, IdentifiabilityError) as e:
            score.skipped = f"not identifiable in a training fold: {e}"
            continue
        d2 = np.einsum("ri,ri->r", cv.residuals, cv.residuals)
        score.cv_rms, score.cv_max = float(cv.distance_rms), float(cv.distance_max)
        score.fold_rms = tuple(float(np.sqrt(d2[fold_of_row == f].mean())) for f in range(folds))
        score.cv_se = float(np.std(score.fold_rms, ddof=1) / np.sqrt(len(score.fold_rms)))
    choice = one_standard_error_choice(scores)
    if choice is not None:
        scores[choice].best = True
    return ComparisonResult(scores, int(folds), None if choice is None else scores[choice].name)
