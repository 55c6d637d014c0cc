"""The one evaluator of via-point movement primitives (VMPs, after Zhou et al. 2019): learner and controller alike.

A VMP (``bikvil_proto.model.VMP``) over the phase s (1 = start → 0 = goal), D-dimensional, is

    y(s) = h(s) + f(s),    f(s) = Σ_k ψ_k(s) w_k / Σ_k ψ_k(s),    ψ_k(s) = exp(−(s − c_k)² / (2 width²))

with the learned shape f (K kernels, weights w (K, D)) and the elementary trajectory h: the piecewise-linear
interpolation, over s, of the anchors (s_j, y_j − f(s_j)) — goal (0, g), every via point (s*, y*), start (1, y0).
So y passes exactly through the start, the goal and every via point and keeps the learned shape in between.
Without via points h(s) = g + (y0 − g)·s − [f(0)(1 − s) + f(1)·s].

Start and goal may be replaced at evaluation (a new scene): then y(s) = F(s) + L(s), where F(s) is y with
y0 = g = 0 (independent of start and goal, so it can be tabulated once) and L is the piecewise-linear
interpolation of (0, g), (s*, 0) for each via point, (1, y0). dy/ds = f′(s) + h′(s), h′ constant per segment.

Pure numpy (works with numpy 1.26 and 2.x).
"""
from __future__ import annotations

import numpy as np

from bikvil_proto.model import VMP


class VMPError(ValueError):
    """A VMP message whose fields do not fit together."""


def phi(s: np.ndarray, centres: np.ndarray, width: float) -> np.ndarray:
    """Normalised kernel activations (n, K): ψ_k(s) / Σ_k ψ_k(s)."""
    s = np.asarray(s, float).reshape(-1, 1)
    psi = np.exp(-((s - centres[None, :]) ** 2) / (2.0 * width ** 2))
    return psi / np.maximum(psi.sum(axis=1, keepdims=True), 1e-300)


def _dphi(s: np.ndarray, centres: np.ndarray, width: float) -> np.ndarray:
    """d/ds of :func:`_phi` (n, K)."""
    s = np.asarray(s, float).reshape(-1, 1)
    psi = np.exp(-((s - centres[None, :]) ** 2) / (2.0 * width ** 2))
    dpsi = -psi * (s - centres[None, :]) / width ** 2
    S = np.maximum(psi.sum(axis=1, keepdims=True), 1e-300)
    return (dpsi * S - psi * dpsi.sum(axis=1, keepdims=True)) / S ** 2


class VMPEval:
    """A VMP message evaluated with a (new) ``start`` and ``goal`` (default: the message's); ``msg`` None or
    without kernels is the plain linear primitive. ``shape_gain`` scales the learned shape f."""

    def __init__(self, msg: VMP | None, start=None, goal=None, shape_gain: float = 1.0):
        if msg is None and (start is None or goal is None):
            raise VMPError("a linear primitive (no VMP message) needs a start and a goal")
        self.y0 = np.asarray(msg.start if start is None else start, dtype=float).ravel()
        self.g = np.asarray(msg.goal if goal is None else goal, dtype=float).ravel()
        d = self.y0.shape[0]
        if self.g.shape != (d,):
            raise VMPError(f"vmp start has {d} values, goal {self.g.size}")
        self.duration = float(msg.duration) if msg is not None else 1.0
        if msg is None or not msg.centres:
            self.c, self.w, self.width = np.zeros(0), np.zeros((0, d)), 1.0
        else:
            self.c = np.asarray(msg.centres, dtype=float)
            try:
                self.w = np.asarray(msg.weights.to_numpy(), dtype=float).reshape(len(self.c), -1)
            except ValueError as e:
                raise VMPError(f"vmp.weights: {e}") from None
            if self.w.shape[1] != d:
                raise VMPError(f"vmp.weights has {self.w.shape[1]} columns, the primitive needs {d}")
            if not msg.width > 0:
                raise VMPError(f"vmp.width must be > 0, got {msg.width}")
            self.width = float(msg.width)
        self.w = self.w * float(shape_gain)
        vias = [] if msg is None else sorted((float(v[0]), np.asarray(v[1:], float)) for v in msg.via_points)
        for s_v, y_v in vias:
            if not 0.0 < s_v < 1.0 or y_v.shape != (d,):
                raise VMPError(f"vmp via point at s={s_v} must have 0 < s < 1 and {d} values")
        #: anchor phases (ascending: goal, via points, start) and the values h takes there
        self.anchor_s = np.array([0.0] + [s for s, _ in vias] + [1.0])
        values = np.stack([self.g] + [y for _, y in vias] + [self.y0])
        self.anchor_h = values - self.shape(self.anchor_s)
        self._slope = np.diff(self.anchor_h, axis=0) / np.diff(self.anchor_s)[:, None]
        self.via_s, self.via_y = self.anchor_s[1:-1], values[1:-1]

    def shape(self, s) -> np.ndarray:
        """The learned shape term f(s) (n, D) for phases s."""
        s = np.atleast_1d(np.asarray(s, float))
        if self.c.size == 0:
            return np.zeros((s.size, self.y0.size))
        return phi(s, self.c, self.width) @ self.w

    def shape_ds(self, s) -> np.ndarray:
        """df/ds (n, D)."""
        s = np.atleast_1d(np.asarray(s, float))
        if self.c.size == 0:
            return np.zeros((s.size, self.y0.size))
        return _dphi(s, self.c, self.width) @ self.w

    def evaluate(self, s) -> np.ndarray:
        """y(s): (D,) for a scalar phase, (n, D) for an array (s clipped to [0, 1])."""
        scalar = np.ndim(s) == 0
        sv = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
        h = np.stack([np.interp(sv, self.anchor_s, self.anchor_h[:, k]) for k in range(self.y0.size)], axis=1)
        y = h + self.shape(sv)
        return y[0] if scalar else y

    def derivative(self, s) -> np.ndarray:
        """dy/ds, shaped like :meth:`evaluate` (h′ of the segment holding s; at an anchor, the segment above)."""
        scalar = np.ndim(s) == 0
        sv = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
        seg = np.clip(np.searchsorted(self.anchor_s, sv, side="right") - 1, 0, len(self._slope) - 1)
        dy = self._slope[seg] + self.shape_ds(sv)
        return dy[0] if scalar else dy

    def __call__(self, s: float) -> np.ndarray:
        """y(s) for a scalar phase."""
        return self.evaluate(float(s))

    def ds(self, s: float) -> np.ndarray:
        """dy/ds for a scalar phase."""
        return self.derivative(float(s))


def evaluate(vmp: VMP, s, start=None, goal=None) -> np.ndarray:
    """y(s) of ``vmp`` (optionally with a new start and goal): (D,) for a scalar s, (n, D) for an array."""
    return VMPEval(vmp, start, goal).evaluate(s)


def shape(vmp: VMP, s) -> np.ndarray:
    """The learned shape term f(s) (n, D) for phases s (n,)."""
    return VMPEval(vmp).shape(s)


def rollout(vmp: VMP, n: int, start=None, goal=None) -> np.ndarray:
    """n samples (n, D) of y from the start (s = 1) to the goal (s = 0), uniform in time."""
    if n < 2:
        raise ValueError(f"rollout needs n >= 2 samples, got {n}")
    return evaluate(vmp, np.linspace(1.0, 0.0, n), start, goal)


def adapt(vmp: VMP, start=None, goal=None, via=()) -> VMP:
    """A copy of ``vmp`` passing exactly through ``start`` (s = 1), ``goal`` (s = 0) and each ``(s, y)`` in
    ``via`` (0 < s < 1; a via point at the phase of an earlier one replaces it). The learned shape is kept."""
    D = len(vmp.goal)

    def vec(name, v):
        a = np.asarray(v, float).ravel()
        if a.shape != (D,) or not np.all(np.isfinite(a)):
            raise ValueError(f"VMP {name}: expected {D} finite values, got {np.asarray(v).shape}")
        return [float(x) for x in a]

    vias = {float(v[0]): list(v[1:]) for v in vmp.via_points}
    for i, item in enumerate(via):
        try:
            s, y = item
            s = float(s)
        except (TypeError, ValueError):
            raise ValueError(f"VMP via point {i}: expected (s, y), got {item!r}") from None
        if not 0.0 < s < 1.0:
            raise ValueError(f"VMP via point {i}: phase s={s} must lie strictly between 0 (goal) and 1 (start)")
        vias[s] = vec(f"via point {i}", y)
    return VMP(centres=list(vmp.centres), width=vmp.width, weights=vmp.weights,
               start=vec("start", start) if start is not None else list(vmp.start),
               goal=vec("goal", goal) if goal is not None else list(vmp.goal),
               duration=vmp.duration, via_points=[[s, *vias[s]] for s in sorted(vias, reverse=True)])

