"""A VMP's shape term sampled once, for a control cycle that cannot afford kernel sums.

A VMP (``bikvil_shared.vmp``) is y(s) = h(s) + f(s): the learned shape f does not depend on the start y0, the
goal g or the via points, and h is piecewise linear through the anchors (s_j, y_j − f(s_j)). So f and f′ are read
once off ``VMPEval`` on n points of s ∈ [0, 1]; a cycle then evaluates f by cubic Hermite interpolation (from the
sampled values and slopes, error O(h⁴)) and f′ by linear interpolation (O(h²)), h = 1/(n − 1), and h exactly —
a few multiply-adds instead of two Gaussian kernel sums per constraint.
"""
from __future__ import annotations

import numpy as np

from bikvil_proto.model import VMP

from .vmp import VMPEval

#: samples of s ∈ [0, 1]
TABLE_SIZE = 257


class ShapeTable:
    """f̃(s), f̃′(s) of one VMP message (``msg`` None or without kernels: a straight line, f̃ = 0)."""

    def __init__(self, msg: VMP | None, dim: int, n: int = TABLE_SIZE):
        self.dim = dim
        self.flat = msg is None or not msg.centres
        self.n1 = n - 1
        self.h = 1.0 / self.n1
        #: anchors of the elementary trajectory h: phases (goal 0, via points, start 1), the via points' values
        #: and the learned shape f there (bikvil_shared.vmp: h interpolates y_j − f(s_j) linearly)
        self.anchor_s = np.array([0.0, 1.0])
        self.via_y = np.zeros((0, dim))
        self.f_anchor = np.zeros((2, dim))
        if self.flat:
            return
        ev = VMPEval(msg, np.zeros(dim), np.zeros(dim))
        self.anchor_s = ev.anchor_s
        self.via_y = ev.via_y
        self.f_anchor = ev.shape(ev.anchor_s)
        s = np.linspace(0.0, 1.0, n)
        F = ev.shape(s)                                     # the smooth learned shape f (no kinks)
        hD = ev.shape_ds(s) * self.h                        # slopes per sample step
        if not (np.isfinite(F).all() and np.isfinite(hD).all()):
            raise ValueError("vmp: the movement primitive is not finite (weights, centres or width)")
        #: per segment i: rows f̃_i, h·f̃′_i, f̃_{i+1}, h·f̃′_{i+1} (one small product per evaluation)
        self.G = np.stack([F[:-1], hD[:-1], F[1:], hD[1:]], axis=1)

    def __call__(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(f̃(s), df̃/ds) for s clipped to [0, 1]."""
        if self.flat:
            z = np.zeros(self.dim)
            return z, z
        x = (0.0 if s < 0.0 else 1.0 if s > 1.0 else s) * self.n1
        i = min(int(x), self.n1 - 1)
        t = x - i
        t2 = t * t
        t3 = t2 * t
        n1 = self.n1
        C = np.array(((2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, 3 * t2 - 2 * t3, t3 - t2),   # Hermite basis
                      (0.0, (1.0 - t) * n1, 0.0, t * n1)))                               # linear in f̃′
        fd = C @ self.G[i]
        return fd[0], fd[1]


class FastVMP:
    """y(s) and dy/ds of a VMP with start ``y0`` and goal ``g`` from a :class:`ShapeTable`: y = h(s) + f(s),
    f from the table, h the piecewise-linear interpolation of the anchors (s_j, y_j − f(s_j)) through the goal,
    the via points and the start (``bikvil_shared.vmp``, the learner's formula)."""

    def __init__(self, table: ShapeTable, start: np.ndarray, goal: np.ndarray):
        self.table = table
        self.y0 = np.asarray(start, dtype=float)
        self.g = np.asarray(goal, dtype=float)
        self._s = table.anchor_s
        self._h = np.vstack([self.g, table.via_y, self.y0]) - table.f_anchor
        self._slope = np.diff(self._h, axis=0) / np.diff(self._s)[:, None]

    @property
    def anchor_s(self) -> np.ndarray:
        """Phases of h's anchors (goal 0, via points, start 1)."""
        return self._s

    def h_at(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(h(s), dh/ds) of the piecewise-linear part (s clipped to [0, 1])."""
        s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
        i = 0 if len(self._s) == 2 else min(int(np.searchsorted(self._s, s, side="right")) - 1, len(self._slope) - 1)
        return self._h[i] + self._slope[i] * (s - self._s[i]), self._slope[i]

    def eval(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(y(s), dy/ds)."""
        f, df = self.table(s)
        h, dh = self.h_at(s)
        return h + f, dh + df
