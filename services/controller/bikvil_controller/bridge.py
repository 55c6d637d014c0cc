"""Bridge plant: the real-robot path. The controller publishes :class:`JointTargets` on
``bikvil/robot/<robot>/joint_targets`` every cycle and reads :class:`JointStates` from
``bikvil/robot/<robot>/joint_states``; a bridge process next to the robot (ArmarX, ROS 2) turns targets into
its joint controllers' commands and publishes the measured state (docs/controller.md describes the contract).
"""
from __future__ import annotations

import threading
import time

import numpy as np

from bikvil_proto.controller import JointStates, JointTargets
from bikvil_shared import topics

from .robot import JOINT_NAMES, NQ


class BridgePlant:
    """Plant behind a bridge on the bus; ``state_timeout``: joint states older than this make it not ready."""

    name = "bridge"

    def __init__(self, bus, robot: str, state_timeout: float = 0.2, limits: tuple | None = None):
        self.bus = bus
        self.robot = robot
        self.state_timeout = state_timeout
        self.limits = limits
        self._lock = threading.Lock()
        self.q = np.zeros(NQ)
        self.dq = np.zeros(NQ)
        self.stamp = 0.0
        self.rejected = 0
        self._pub = bus.publisher(topics.ROBOT_JOINT_TARGETS.key(robot=robot), block=True)
        bus.subscribe(topics.ROBOT_JOINT_STATES.key(robot=robot), self._on_states)

    def _on_states(self, key: str, msg: JointStates) -> None:
        if tuple(msg.joint_names) != JOINT_NAMES or len(msg.q) != NQ or len(msg.dq) != NQ:
            self.rejected += 1  # a bridge with another joint order or size: ignore, it never becomes ready
            return
        with self._lock:
            self.q, self.dq, self.stamp = np.asarray(msg.q, float), np.asarray(msg.dq, float), time.time()

    def ready(self) -> tuple[bool, str]:
        age = time.time() - self.stamp
        if self.stamp == 0.0:
            why = f"; {self.rejected} rejected (joint names must be {', '.join(JOINT_NAMES)})" if self.rejected else ""
            return False, f"no joint states from the bridge on {topics.ROBOT_JOINT_STATES.key(robot=self.robot)}{why}"
        if age > self.state_timeout:
            return False, f"bridge joint states are {age:.2f} s old (timeout {self.state_timeout} s)"
        return True, ""

    def reset(self, q: np.ndarray) -> None:
        """A real robot is where it is: nothing to reset."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return self.q.copy(), self.dq.copy()

    def command(self, dq: np.ndarray, dt: float, hands_closed: dict[str, bool], grasped=None) -> None:
        q, _ = self.read()
        target = q + np.asarray(dq, float) * dt
        if self.limits is not None:
            target = np.clip(target, *self.limits)
        self._pub.put(JointTargets(joint_names=list(JOINT_NAMES), q=target.tolist(), dq=list(map(float, dq)),
                                   dt=dt, hands_closed=dict(hands_closed)))

    def halt(self) -> None:
        q, _ = self.read()
        self._pub.put(JointTargets(joint_names=list(JOINT_NAMES), q=q.tolist(), dq=[0.0] * NQ, dt=0.0, halt=True))

    def close(self) -> None:
        pass
