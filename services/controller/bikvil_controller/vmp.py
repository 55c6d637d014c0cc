"""A small evaluator of the task model's via-point movement primitives (VMPs).

Phase s runs from 1 (start) to 0 (goal). With Gaussian kernels ψ_k(s) = exp(−(s − c_k)² / (2 width²)):

    y(s) = h(s) + f(s),   h(s) = g + (y0 − g)·s,   f(s) = Σ_k ψ_k(s) w_k / Σ_k ψ_k(s)

Reproduction adapts start and goal (via-point modulation at the ends): the shape term is corrected by the
line through its end values, f̃(s) = f(s) − [f(0)·(1 − s) + f(1)·s], so that y(1) = y0 and y(0) = g exactly
for any new y0 and g while the learned shape in between is kept.
"""
from __future__ import annotations

import numpy as np

from bikvil_proto.model import VMP


class VMPError(ValueError):
    """A VMP message whose fields do not fit together."""


class VMPEval:
    """Evaluate a VMP message (or a plain linear primitive when ``msg`` is None) with new start/goal."""

    def __init__(self, msg: VMP | None, start: np.ndarray, goal: np.ndarray, shape_gain: float = 1.0):
        self.y0 = np.asarray(start, dtype=float)
        self.g = np.asarray(goal, dtype=float)
        d = self.y0.shape[0]
        if msg is None or not msg.centres:
            self.c = np.zeros(0)
            self.w = np.zeros((0, d))
            self.width = 1.0
            self.duration = msg.duration if msg is not None else 1.0
        else:
            self.c = np.asarray(msg.centres, dtype=float)
            try:
                self.w = np.asarray(msg.weights.to_numpy(), dtype=float).reshape(len(self.c), -1)
            except ValueError as e:
                raise VMPError(f"vmp.weights: {e}") from None
            if self.w.shape[1] != d:
                raise VMPError(f"vmp.weights has {self.w.shape[1]} columns, the constraint needs {d}")
            if not msg.width > 0:
                raise VMPError(f"vmp.width must be > 0, got {msg.width}")
            self.width = float(msg.width)
            self.duration = float(msg.duration)
        self.w = self.w * shape_gain
        self._f0 = self._shape(0.0)
        self._f1 = self._shape(1.0)

    def _shape(self, s: float) -> np.ndarray:
        if self.c.size == 0:
            return np.zeros_like(self.y0)
        psi = np.exp(-(s - self.c) ** 2 / (2 * self.width ** 2))
        return psi @ self.w / max(psi.sum(), 1e-12)

    def _shape_ds(self, s: float) -> np.ndarray:
        if self.c.size == 0:
            return np.zeros_like(self.y0)
        psi = np.exp(-(s - self.c) ** 2 / (2 * self.width ** 2))
        dpsi = -psi * (s - self.c) / self.width ** 2
        S, dS = max(psi.sum(), 1e-12), dpsi.sum()
        return (dpsi @ self.w * S - psi @ self.w * dS) / S ** 2

    def __call__(self, s: float) -> np.ndarray:
        """Position y(s)."""
        s = float(np.clip(s, 0.0, 1.0))
        corr = self._f0 * (1 - s) + self._f1 * s
        return self.g + (self.y0 - self.g) * s + self._shape(s) - corr

    def ds(self, s: float) -> np.ndarray:
        """dy/ds."""
        s = float(np.clip(s, 0.0, 1.0))
        return (self.y0 - self.g) + self._shape_ds(s) - (self._f1 - self._f0)
