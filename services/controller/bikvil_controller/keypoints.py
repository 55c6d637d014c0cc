"""The keypoint tasks of the transporting hands, all constraints at once (n tasks → a handful of array operations).

For task i with master frame (R_i, o_i) (base frame), keypoint p_i fixed in its hand's TCP frame (T = [R_t, p_t]),
r_i = R_t p_i, x_i = r_i + p_t, x̄_i = R_iᵀ(x_i − o_i), VMP ȳ_i(s) = h_i(s) + f_i(s) (h piecewise linear through
the VMP's anchors, f its learned shape: :class:`.vmp_table.FastVMP`) and residual e_i:

    J_k,i = J_v − [r_i]× J_ω = J_v − R_t [p_i]× R_tᵀ J_ω      ([p_i]× constant: one batched product per cycle)
    b_i   = R_i · (w1_i (ȳ′_i ṡ − k_p (x̄_i − ȳ_i)) − w2_i k_p e_i) / (w1_i + w2_i),   weight w1_i + w2_i

(w1 = w_p·w_track, w2 = w_p·w_manifold·(1 − s)²: tracking and manifold rows share J_k and are merged; same
minimiser). p2p, p2l and p2P residuals are linear, e_i = P_i(x̄_i − a_i) (P = I, I − uuᵀ, nnᵀ); p2c and p2S
residuals come from their closest-point search per task. f_i, f′_i from each VMP's :class:`.vmp_table.ShapeTable`
(same sampling for all, so one Hermite coefficient matrix serves every task); h_i is one line for a VMP without
via points (all of them: one array operation), else evaluated per task.
"""
from __future__ import annotations

import numpy as np

from .vmp_table import TABLE_SIZE, FastVMP

_LINEAR = ("p2p", "p2l", "p2P")


class KeypointBatch:
    """Constant per-task arrays of the hands' keypoint tasks (built once, when every task has its VMP);
    ``hands[i]``: which of the hands given to :meth:`rows` task i belongs to."""

    def __init__(self, tasks: list, kp_tcp: list[np.ndarray], vmps: list[FastVMP], w_p: list[float],
                 hands: list[int] | None = None):
        n = len(tasks)
        self.hands = np.zeros(n, dtype=int) if hands is None else np.asarray(hands, dtype=int)
        self.tasks = tasks
        self.names = [t.name for t in tasks]
        self.kp = np.array(kp_tcp, dtype=float)                        # (n, 3) keypoints in the TCP frame
        self.K = np.zeros((n, 3, 3))                                    # [p_i]×
        p = self.kp
        self.K[:, 0, 1], self.K[:, 0, 2], self.K[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
        self.K[:, 1, 0], self.K[:, 2, 0], self.K[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
        self.vmps = vmps
        self.line = all(len(v.anchor_s) == 2 for v in vmps)            # no via points: h(s) = h(0) + h′·s
        if self.line:
            self.h0 = np.array([v.h_at(0.0)[0] for v in vmps])
            self.dh = np.array([v.h_at(0.0)[1] for v in vmps])
        self.w_p = np.asarray(w_p, dtype=float)
        self.G = np.zeros((n, TABLE_SIZE - 1, 4, 3))                    # VMP shape tables (zeros: straight line)
        for i, v in enumerate(vmps):
            if not v.table.flat:
                self.G[i] = v.table.G
        self.P = np.array([t.constraint.P if t.constraint.type in _LINEAR else np.zeros((3, 3)) for t in tasks])
        self.a = np.array([t.constraint.anchor for t in tasks])
        self.nonlinear = [i for i, t in enumerate(tasks) if t.constraint.type not in _LINEAR]

    def rows(self, frames: list[tuple[np.ndarray, np.ndarray]], Ts: list[np.ndarray], Js: list[np.ndarray],
             s: float, sdot: float, k_p: float, w_track: float, w_manifold: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A (3n, nv), b (3n,), row weights (3n,), residual norms (n,)) of this cycle; ``Ts``, ``Js``: each
        hand's TCP pose and Jacobian."""
        n = len(self.tasks)
        R = np.array([f[0] for f in frames])                           # (n, 3, 3)
        o = np.array([f[1] for f in frames])                           # (n, 3)
        T = np.array(Ts)[self.hands]                                   # (n, 4, 4) each task's TCP
        J = np.array(Js)[self.hands]                                   # (n, 6, nv)
        Rt = T[:, :3, :3]
        r = (Rt @ self.kp[:, :, None])[:, :, 0]
        xl = (R.transpose(0, 2, 1) @ (r + T[:, :3, 3] - o)[:, :, None])[:, :, 0]   # Rᵀ (x − o)
        sc = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
        n1 = TABLE_SIZE - 1
        x = sc * n1
        i = min(int(x), n1 - 1)
        t = x - i
        t2, t3 = t * t, t * t * t
        C = np.array(((2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, 3 * t2 - 2 * t3, t3 - t2),
                      (0.0, (1.0 - t) * n1, 0.0, t * n1)))
        fd = C @ self.G[:, i]                                           # (n, 2, 3): f̃, f̃′
        if self.line:
            h, dh = self.h0 + self.dh * sc, self.dh
        else:
            hs = [v.h_at(sc) for v in self.vmps]
            h, dh = np.array([a for a, _ in hs]), np.array([b for _, b in hs])
        yl = h + fd[:, 0]
        dyl = dh + fd[:, 1]
        e = (self.P @ (xl - self.a)[:, :, None])[:, :, 0]
        for j in self.nonlinear:
            e[j] = self.tasks[j].constraint.residual(xl[j])
        w1 = self.w_p * w_track
        w2 = self.w_p * (w_manifold * (1.0 - s) ** 2)
        ws = w1 + w2
        bl = (w1[:, None] * (dyl * sdot - k_p * (xl - yl)) - (w2 * k_p)[:, None] * e) / np.maximum(ws, 1e-300)[:, None]
        b = (R @ bl[:, :, None])[:, :, 0]
        A = J[:, :3] - Rt @ (self.K @ (Rt.transpose(0, 2, 1) @ J[:, 3:]))   # (n, 3, nv)
        return A.reshape(3 * n, -1), b.reshape(-1), np.repeat(ws, 3), np.sqrt((e * e).sum(axis=1))
