r"""The column-scaled measurement rows of the candidate poses, held or computed block by block.

.. math:: \tilde F_i = F_i(q_i)\,\mathrm{diag}(s), \qquad
    s_a = 1/\sqrt{\mathrm{mean}_{i,r} F_{ira}^2}

Up to ``memory`` bytes (10^5 kr270 candidates take 240 MB) the rows of every
candidate are held. Beyond, only the poses are: every pass over all the
candidates (the equivalence-theorem check, the sensitivities that rank them)
computes the rows again, ``block`` poses at a time, and keeps one block. The
column scale then comes from a random sample of the candidates (it only
conditions the numbers; every value reported is scale-free).
"""

import numpy as np

from .information import measurement_rows

__all__ = ["CandidateRows", "rows_in_blocks"]


def rows_in_blocks(robot, q, unknowns, scale=None, block=2048, station=None, visible=None):
    """Measurement rows of many configurations, computed in blocks: (K, rows, n_x), optionally scaled
    (``station``, ``visible``: see :func:`doe.information.measurement_rows`)."""
    q = robot.check_joints(q)
    K = q.shape[0]

    def rows(a, b):
        kw = {}
        if station is not None:
            kw["station"] = station[a:b]
        if visible is not None:
            kw["visible"] = visible[a:b]
        return measurement_rows(robot, q[a:b], unknowns, **kw)

    first = rows(0, min(block, K))
    out = np.empty((K,) + first.shape[1:])
    out[:first.shape[0]] = first
    for start in range(block, K, block):
        out[start:start + block] = rows(start, start + block)
    if scale is not None:
        out *= scale
    return out


class CandidateRows:
    """Rows of K candidate poses: :meth:`rows` of some, :meth:`blocks` of all.

    Parameters
    ----------
    robot : model.Robot
    unknowns : model.unknowns.Unknowns
    q : array, shape (K, n_joints), [deg or mm]
        Candidate poses (checked by the caller).
    rows : array, shape (K, rows, n_x), [mm per unit], optional
        Their unscaled rows when already computed (scaled in place and held).
    memory : int
        Bytes the rows of all candidates may take to be held.
    block : int
        Poses per block when they are not.
    sample : int
        Candidates whose rows give the column scale when they are not held.
    seed : int
        Seed of that sample.
    station : int array (K,), optional
        Tracker placement of each candidate (see :func:`doe.information.measurement_rows`).
    visible : bool array (K, n_points), optional
        The points each candidate shows its tracker.
    """

    def __init__(self, robot, unknowns, q, *, rows=None, memory=2 ** 28, block=1024, sample=20000, seed=0,
                 station=None, visible=None):
        from .relaxation import column_scale

        self.robot, self.unknowns, self.q = robot, unknowns, q
        self.station, self.visible = station, visible
        self.block = int(block)
        n_rows = 3 * robot.n_points
        if rows is None and self.K * n_rows * unknowns.size * 8 > memory:
            self._held = None
            pick = np.sort(np.random.default_rng(seed).choice(self.K, size=min(self.K, sample), replace=False))
            self.scale = column_scale(self._computed(pick))
        else:
            F = self._computed(np.arange(self.K)) if rows is None else rows
            self.scale = column_scale(F)
            F *= self.scale
            self._held = F

    @property
    def K(self):
        return self.q.shape[0]

    @property
    def held(self):
        """True when the rows of every candidate are in memory."""
        return self._held is not None

    @property
    def F(self):
        """Rows of every candidate (K, rows, n_x); only when :attr:`held`."""
        if self._held is None:
            raise MemoryError(f"the rows of the {self.K} candidates are not held; use blocks()")
        return self._held

    def rows(self, idx):
        """Scaled rows of the candidates idx: array, shape (len(idx), rows, n_x)."""
        idx = np.asarray(idx, dtype=int)
        if self._held is not None:
            return self._held[idx]
        return self._computed(idx, self.scale)

    def _computed(self, idx, scale=None):
        return rows_in_blocks(self.robot, self.q[idx], self.unknowns, scale, self.block,
                              None if self.station is None else self.station[idx],
                              None if self.visible is None else self.visible[idx])

    def blocks(self):
        """(start, rows of candidates start..start+len) of every candidate, one block at a time."""
        if self._held is not None:
            yield 0, self._held
            return
        for start in range(0, self.K, self.block):
            yield start, self.rows(np.arange(start, min(self.K, start + self.block)))

    def sensitivities(self, criterion, M):
        r""":math:`d_i(M)` of every candidate (``criterion.sensitivities`` block by block): array (K,).

        The criterion must be a function of M and each :math:`F_i` alone (see
        :meth:`doe.criteria.Criterion.blockwise`)."""
        d = np.empty(self.K)
        for start, F in self.blocks():
            d[start:start + F.shape[0]] = criterion.sensitivities(M, F)
        return d

    def information(self, weights):
        r""":math:`M = \sum_i w_i \tilde F_i^T \tilde F_i` from the rows of the support alone."""
        from .criteria import information

        w = np.asarray(weights, dtype=float)
        support = np.flatnonzero(w > 0)
        return information(self.rows(support), w[support])
