r"""Measurement weights: the tracker's error model and the whitening of each point.

.. math::
    \Sigma_r = A^2\, \ell\ell^T + s^2\,(I - \ell\ell^T), \qquad
    \ell = y_r / |y_r|, \quad s = B + 10^{-6}\, C\, |y_r|

(paper eqs. 23-24 and 28-29): radial std ``A`` [mm] along the line of sight
from the station (the tracker frame's origin), transverse std ``B`` [mm] plus
``C`` [µm per m] of distance. Each residual is whitened by
:math:`L_r = \Sigma_r^{-1/2} = \ell\ell^T / A + (I - \ell\ell^T)/s`, so that
:math:`L_r^T L_r = \Sigma_r^{-1} = W_r`. The isotropic default is
:math:`L_r = I` (weights 1/mm²).
"""

import numpy as np

from model.errors import UserError

__all__ = ["parse_tracker_noise", "tracker_covariance", "whitening", "isotropic_equivalent_variance"]


def parse_tracker_noise(text):
    """``"A,B,C"`` -> (A [mm], B [mm], C [µm per m]); A > 0, B >= 0, C >= 0, B + C > 0."""
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise UserError(f"--tracker-noise {text!r}: expected three numbers A,B,C (radial std mm, "
                        "transverse std mm, transverse growth um per m)")
    check_tracker_noise(values, what=f"--tracker-noise {text!r}")
    return values


def check_tracker_noise(tracker_noise, what="tracker_noise"):
    """Validate (A, B, C): the covariance must be positive definite."""
    A, B, C = (float(v) for v in tracker_noise)
    from model.ranges import MAX_SIGMA_MM

    if not (A <= MAX_SIGMA_MM and B <= MAX_SIGMA_MM and C <= 1e6):
        raise UserError(f"{what}: A and B at most {MAX_SIGMA_MM:g} mm, C at most 1e6 um/m: larger values are not "
                        "physically sensible for a tracker")
    if A <= 0 or B < 0 or C < 0 or (B == 0 and C == 0):
        raise UserError(f"{what}: need radial std A > 0 mm, transverse std B >= 0 mm and C >= 0 um/m "
                        "with B or C > 0 (the covariance must be positive definite)")
    return A, B, C


def _line_of_sight(points_in_tracker):
    y = np.asarray(points_in_tracker, dtype=float).reshape(-1, 3)
    d = np.linalg.norm(y, axis=1)
    if np.any(d <= 0):
        raise UserError("tracker noise model: a measured point lies at the tracker's origin "
                        "(no line of sight)")
    return y / d[:, None], d


def tracker_covariance(points_in_tracker, tracker_noise):
    r"""Covariance :math:`\Sigma_r` of each measured point.

    Parameters
    ----------
    points_in_tracker : array, shape (n, 3), [mm]
    tracker_noise : (A [mm], B [mm], C [µm per m])

    Returns
    -------
    array, shape (n, 3, 3), [mm²]
    """
    A, B, C = check_tracker_noise(tracker_noise)
    ell, d = _line_of_sight(points_in_tracker)
    s = B + 1e-6 * C * d
    P = np.einsum("ni,nj->nij", ell, ell)
    return A * A * P + (s * s)[:, None, None] * (np.eye(3) - P)


def whitening(points_in_tracker, tracker_noise=None):
    r"""Whitening matrices :math:`L_r = \Sigma_r^{-1/2}` of each point, or None (isotropic).

    Parameters
    ----------
    points_in_tracker : array, shape (n, 3), [mm]
    tracker_noise : (A [mm], B [mm], C [µm per m]) or None

    Returns
    -------
    array, shape (n, 3, 3), [1/mm], or None for the isotropic default (L = I)
    """
    if tracker_noise is None:
        return None
    A, B, C = check_tracker_noise(tracker_noise)
    ell, d = _line_of_sight(points_in_tracker)
    s = B + 1e-6 * C * d
    P = np.einsum("ni,nj->nij", ell, ell)
    return P / A + (np.eye(3) - P) / s[:, None, None]


def isotropic_equivalent_variance(points_in_tracker, tracker_noise=None):
    r"""Mean of :math:`\mathrm{trace}(\Sigma_r)/3` over the points [mm²] (1 for the isotropic default)."""
    if tracker_noise is None:
        return 1.0
    S = tracker_covariance(points_in_tracker, tracker_noise)
    return float(np.mean(np.trace(S, axis1=1, axis2=2)) / 3.0)
