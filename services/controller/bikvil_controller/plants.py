"""Plants: what the controller commands. Every plant takes joint velocity commands in the shared joint order
(:data:`.robot.JOINT_NAMES`) and hand open/close commands, and reports measured joint positions/velocities.

- :class:`KinematicPlant`: integrates the commanded velocities exactly (clipped to the joint limits) — fast,
  for tests and benchmarks;
- ``mujoco_plant.MujocoPlant``: physics (objects, welds, table contacts);
- ``bridge.BridgePlant``: a real robot behind a bridge on the bus.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class Plant(Protocol):
    name: str

    def reset(self, q: np.ndarray) -> None: ...

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, dq) measured."""

    def command(self, dq: np.ndarray, dt: float, hands_closed: dict[str, bool],
                grasped: dict[str, str] | None = None) -> None:
        """Apply joint velocities ``dq`` for ``dt`` seconds (advances simulated time); ``grasped``: side →
        the object the controller believes that hand holds."""

    def halt(self) -> None:
        """Zero velocity, hold the current position."""

    def close(self) -> None: ...


class KinematicPlant:
    """q ← clip(q + dq·dt, limits); velocities are what was commanded (zero after :meth:`halt`)."""

    name = "kinematic"

    def __init__(self, lower: np.ndarray, upper: np.ndarray, q0: np.ndarray | None = None):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.q = np.zeros_like(self.lower) if q0 is None else np.asarray(q0, float).copy()
        self.dq = np.zeros_like(self.q)
        self.hands_closed = {"left": False, "right": False}
        self.t = 0.0

    def reset(self, q: np.ndarray) -> None:
        self.q = np.asarray(q, float).copy()
        self.dq[:] = 0.0

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.dq.copy()

    def command(self, dq: np.ndarray, dt: float, hands_closed: dict[str, bool],
                grasped: dict[str, str] | None = None) -> None:
        q_new = np.clip(self.q + np.asarray(dq, float) * dt, self.lower, self.upper)
        self.dq = (q_new - self.q) / dt if dt > 0 else np.zeros_like(self.q)
        self.q = q_new
        self.hands_closed = dict(hands_closed)
        self.t += dt

    def halt(self) -> None:
        self.dq[:] = 0.0

    def close(self) -> None:
        pass
