r"""Whether a plan's predicted criterion holds away from the nominal geometry.

.. math::
    e(q) = \min_{k \le K} \mathrm{eff}\Big(\Phi\big(M(q;\, \theta_k)\big),\ \Phi\big(M(q;\, \theta_0)\big)\Big),
    \qquad \theta_k \sim \text{the deviation prior}

A plan is designed at the nominal geometry :math:`\theta_0`, but it is measured
on the real robot, somewhere in the deviation prior (``doe simulate``'s
0.5 mm / 0.05 deg and 0.5 mm on the tool points), and its covariance, hence its
rho0, is the one at that geometry. For most plans the two agree to 0.1%. The
test-pose criterion alone rewards plans that leave directions the test pose
does not see at nominal barely determined; a small change of geometry turns
them towards the test pose and rho0 grows tenfold (seen: a 6-pose kr270 plan
predicted 3.5 um and gave 43 um in Monte Carlo). ``e(q)`` re-evaluates the
criterion at K geometries drawn from the prior (fixed seed, so the test is a
deterministic function of the plan) and compares it with the nominal value
by the criterion's own efficiency (:math:`\Phi_0/\Phi_k` for test-pose, A, E;
:math:`\exp((\Phi_0-\Phi_k)/p)` for D).
"""

import numpy as np

from .information import measurement_rows

__all__ = ["PriorGeometries", "prior_efficiency", "ROBUST_EFFICIENCY"]

#: Efficiency at every prior geometry a refined plan must keep: rho0 within 2% (1/1.02^2).
ROBUST_EFFICIENCY = 1.0 / 1.02 ** 2


class PriorGeometries:
    """K robots drawn from the deviation prior (and the nominal one), for :func:`prior_efficiency`.

    Parameters
    ----------
    robot : model.Robot
    draws : int
        K.
    deviation_std : (float [mm], float [deg])
        Std of the drawn length and angle deviations (``doe simulate``'s default); the tool
        points move by the first.
    seed : int
    fix : sequence of str
        Parameters held at nominal (not drawn).
    """

    def __init__(self, robot, draws=8, deviation_std=None, seed=0, fix=()):
        from .simulate import DEFAULT_DEVIATION_STD, _draw_deviations

        std = DEFAULT_DEVIATION_STD if deviation_std is None else deviation_std
        rng = np.random.default_rng(seed)
        self.nominal = robot
        self.robots = []
        for _ in range(int(draws)):
            dev = _draw_deviations(robot, rng, std, set(fix))
            points = robot.tool_points + rng.normal(0.0, std[0], size=robot.tool_points.shape)
            self.robots.append(robot.calibrated(dev, points))


def prior_efficiency(geometries, unknowns, q, repeats, criterion, scale, *, station=None, visible=None):
    """The plan's worst efficiency over the prior geometries against its nominal value (see module).

    Parameters
    ----------
    geometries : PriorGeometries
    unknowns : model.unknowns.Unknowns
    q : array, shape (m, n_joints), [deg or mm]
    repeats : array, shape (m,)
    criterion : doe.criteria.Criterion
        In the column-scaled coordinates given by ``scale``.
    scale : array, shape (n_x,)
    station, visible : arrays (m,) and (m, n_points), optional
        As :func:`doe.information.measurement_rows`.

    Returns
    -------
    float in [0, 1]; 0 when the plan is singular at a drawn geometry (or at nominal).
    """
    r = np.asarray(repeats, dtype=float)
    kw = {k: v for k, v in (("station", station), ("visible", visible)) if v is not None}

    def value(robot):
        F = measurement_rows(robot, q, unknowns, **kw) * scale
        return float(criterion.value(np.einsum("i,ira,irb->ab", r, F, F)))

    v0 = value(geometries.nominal)
    if not np.isfinite(v0):
        return 0.0
    worst = 1.0
    for robot in geometries.robots:
        vk = value(robot)
        worst = min(worst, criterion.relative_efficiency(vk, v0) if np.isfinite(vk) else 0.0)
    return float(worst)
