"""Weighted least-squares differential IK as a box-constrained QP, with joint position, velocity and
acceleration limits.

    min_v  Σ_i w_i ‖A_i v − b_i‖² + λ‖v‖²
    s.t.   max(−v_max, v_prev − a_max·dt, −v_stop(q − q_min)) ≤ v ≤ min(v_max, v_prev + a_max·dt, v_stop(q_max − q))

v are joint velocities held for one period dt; v_prev the velocities commanded the period before; each task i
is a row block (a keypoint spring-damper, a pose error, a hold). v_stop(d) = a_max(√(dt² + 2d/a_max) − dt) is
the largest velocity from which a joint d away from its limit still stops in time when braking at a_max
(v·dt + v²/(2a_max) = d); the bound is recursively feasible: braking at a_max from a velocity that satisfied it
satisfies it again the next period, so position limits are never crossed and the QP never becomes infeasible
(if the bounds ever do not overlap — a measured state outside the limits — the acceleration limit wins and the
joint brakes as hard as allowed). This is the admittance controller of Bi-KAC in the limit of zero
admittance mass.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import daqp
import numpy as np
import qpsolvers


@dataclass
class QPSettings:
    """Differential-IK QP settings."""

    #: qpsolvers backend: daqp (fast, dense), proxqp, or osqp (sparse fallback)
    solver: str = "daqp"
    #: Tikhonov damping λ on joint velocities (rad²/s² per unit task error)
    damping: float = 1e-4


class QPError(RuntimeError):
    """The QP solver returned no solution, or its input was not finite."""


def velocity_bounds(q: np.ndarray, v_prev: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray,
                    amax: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(lb, ub) of the next period's joint velocities: velocity, acceleration and braking-distance limits."""
    a_dt = amax * dt
    d_up = np.maximum(upper - q, 0.0)
    d_lo = np.maximum(q - lower, 0.0)
    stop_up = amax * (np.sqrt(dt * dt + 2.0 * d_up / amax) - dt)
    stop_lo = amax * (np.sqrt(dt * dt + 2.0 * d_lo / amax) - dt)
    pv_hi = np.minimum(vmax, stop_up)
    pv_lo = np.maximum(-vmax, -stop_lo)
    acc_lo, acc_hi = v_prev - a_dt, v_prev + a_dt
    lb = np.maximum(pv_lo, acc_lo)
    ub = np.minimum(pv_hi, acc_hi)
    bad = lb > ub
    if bad.any():  # disjoint: the accelerations closest to the position/velocity box (brake as hard as allowed)
        v = np.where(acc_hi < pv_lo, acc_hi, acc_lo)
        lb = np.where(bad, v, lb)
        ub = np.where(bad, v, ub)
    return lb, ub


def brake(v: np.ndarray, amax: np.ndarray, dt: float) -> np.ndarray:
    """One period of a halt: every joint decelerates towards zero at (at most) its acceleration limit."""
    a_dt = amax * dt
    return v - np.clip(v, -a_dt, a_dt)


class TaskStack:
    """Collects weighted tasks A v ≈ b for one cycle (as rows √w·A, √w·b) and solves the QP.

    Rows go into a preallocated buffer; H = MᵀM is formed once per cycle (one small GEMM instead of one per
    task); diagonal tasks (posture) are added to H's diagonal directly."""

    def __init__(self, nv: int, max_rows: int = 128):
        self.nv = nv
        self._M = np.empty((max_rows, nv))
        self._b = np.empty(max_rows)
        self._diag = np.zeros(nv)
        self._fdiag = np.zeros(nv)
        self.rows = 0
        self._no_rows = np.zeros((0, nv))
        self._eye = np.eye(nv)

    def reset(self) -> None:
        """Empty the stack for the next cycle (keeps the buffers)."""
        self.rows = 0
        self._diag[:] = 0.0
        self._fdiag[:] = 0.0

    def _reserve(self, rows: int) -> None:
        while rows > self._b.shape[0]:
            self._M = np.vstack([self._M, np.empty_like(self._M)])
            self._b = np.concatenate([self._b, np.empty_like(self._b)])

    def add(self, A: np.ndarray, b: np.ndarray, weight: float) -> None:
        """Add w‖A v − b‖² to the cost (A: (m, nv), b: (m,))."""
        if weight <= 0:
            return
        m, n = A.shape[0], self.rows
        self._reserve(n + m)
        sw = math.sqrt(weight)
        np.multiply(A, sw, out=self._M[n:n + m])
        np.multiply(b, sw, out=self._b[n:n + m])
        self.rows = n + m

    def add_rows(self, A: np.ndarray, b: np.ndarray, weights: np.ndarray) -> None:
        """Add Σ_r w_r (A_r v − b_r)² (one weight per row; rows of weight 0 add nothing)."""
        m, n = A.shape[0], self.rows
        self._reserve(n + m)
        sw = np.sqrt(weights)
        np.multiply(A, sw[:, None], out=self._M[n:n + m])
        np.multiply(b, sw, out=self._b[n:n + m])
        self.rows = n + m

    def add_diagonal(self, b: np.ndarray, weight: float) -> None:
        """Add w‖v − b‖² (a task on every joint with A = I)."""
        if weight <= 0:
            return
        self._diag += weight
        self._fdiag -= weight * b

    def cost(self, damping: float) -> tuple[np.ndarray, np.ndarray]:
        """(P, f) with ½vᵀPv + fᵀv = ½·(the summed cost) + const (P = MᵀM + diag + λI, f = −Mᵀb − Σ w b)."""
        M, b = self._M[:self.rows], self._b[:self.rows]
        P = M.T @ M
        P.flat[::self.nv + 1] += self._diag + damping
        f = self._fdiag - M.T @ b
        return P, f

    def solve(self, lb: np.ndarray, ub: np.ndarray, settings: QPSettings) -> np.ndarray:
        """Joint velocities within [lb, ub] (from :func:`velocity_bounds`; lb = ub holds a joint)."""
        P, f = self.cost(settings.damping)
        if not (np.isfinite(P).all() and np.isfinite(f).all()):
            raise QPError("QP cost is not finite (a task error or Jacobian is NaN or infinite)")
        if settings.solver == "daqp":  # directly: box constraints as DAQP's simple bounds, no conversions
            v, _, flag, _ = daqp.solve(P, f, self._no_rows, ub, lb)
            v = v if flag > 0 else None
        else:
            v = qpsolvers.solve_qp(P, f, lb=lb, ub=ub, solver=settings.solver)
        if v is None or not np.isfinite(v).all():
            raise QPError(f"QP solver {settings.solver} found no solution")
        return np.minimum(np.maximum(v, lb), ub)
