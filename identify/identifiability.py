r"""Can these data identify these unknowns? Rank of the column-scaled Jacobian.

.. math:: \tilde H = H D^{-1}, \qquad \tilde H^T \tilde H = V \Lambda V^T, \qquad
          s_i = \|\tilde H v_i\| \ (\text{for small } \lambda_i)

The eigen-decomposition of the scaled normal matrix gives the right singular
vectors; a small singular value is then recomputed directly as
:math:`\|\tilde H v_i\|`, which is accurate to rounding of :math:`\tilde H`
itself (not of its square). A singular value below ``rtol`` times the largest
is a combination :math:`\tilde H v \approx 0` that leaves every measurement
unchanged: it is reported by name (the null-space basis brought to reduced
echelon form, so that each combination has one leading unknown), and nothing
is estimated.

The test itself is :mod:`model.identifiability`'s (one rank test, one threshold
``RANK_RTOL``, for every command); identify keeps these names for it.
"""

from model.identifiability import RankReport, describe_combination, rank_report, require_identifiable

__all__ = ["RankReport", "rank_report", "require_identifiable", "describe_combination"]
