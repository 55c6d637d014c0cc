"""Weighted least-squares differential IK as a box-constrained QP.

    min_v  Σ_i w_i ‖A_i v − b_i‖² + λ‖v‖²
    s.t.   max(−v_max, k_lim (q_min − q)/dt) ≤ v ≤ min(v_max, k_lim (q_max − q)/dt)

v are joint velocities; each task i is a row block (a keypoint spring-damper, a pose error, a hold).
This is the admittance controller of Bi-KAC in the limit of zero admittance mass.
"""
from __future__ import annotations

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
    #: fraction of the distance to a position limit that may be covered in one cycle
    limit_gain: float = 0.5


class QPError(RuntimeError):
    """The QP solver returned no solution."""


class TaskStack:
    """Collects weighted tasks A v ≈ b for one cycle and solves the QP."""

    def __init__(self, nv: int):
        self.nv = nv
        self.H = np.zeros((nv, nv))
        self.f = np.zeros(nv)
        self._no_rows = np.zeros((0, nv))

    def add(self, A: np.ndarray, b: np.ndarray, weight: float) -> None:
        """Add w‖A v − b‖² to the cost (A: (m, nv), b: (m,))."""
        if weight <= 0:
            return
        self.H += weight * (A.T @ A)
        self.f -= weight * (A.T @ b)

    def solve(self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray, dt: float,
              settings: QPSettings, active: np.ndarray | None = None) -> np.ndarray:
        """Joint velocities; joints not in ``active`` (bool mask) are held at zero velocity."""
        lb = np.maximum(-vmax, settings.limit_gain * (lower - q) / dt)
        ub = np.minimum(vmax, settings.limit_gain * (upper - q) / dt)
        lb = np.minimum(lb, 0.0)  # a joint outside its limit may always move back (never infeasible)
        ub = np.maximum(ub, 0.0)
        if active is not None:
            lb = np.where(active, lb, 0.0)
            ub = np.where(active, ub, 0.0)
        P = self.H + settings.damping * np.eye(self.nv)
        if settings.solver == "daqp":  # directly: box constraints as DAQP's simple bounds, no conversions
            v, _, flag, _ = daqp.solve(P, self.f, self._no_rows, ub, lb)
            v = v if flag > 0 else None
        else:
            v = qpsolvers.solve_qp(P, self.f, lb=lb, ub=ub, solver=settings.solver)
        if v is None:
            raise QPError(f"QP solver {settings.solver} found no solution")
        return np.clip(v, lb, ub)
