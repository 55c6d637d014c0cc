"""Bridge plant: the real-robot path. The controller publishes :class:`JointTargets` on
``bikvil/robot/<robot>/joint_targets`` every cycle and reads :class:`JointStates` from
``bikvil/robot/<robot>/joint_states``; a bridge process next to the robot (ArmarX, ROS 2) turns targets into
its joint controllers' commands and publishes the measured state (docs/controller.md describes the contract).

Nothing non-finite or outside the joint limits is ever published: a target is built from the measured joints
when they are finite (else from the last published target), clipped to the limits, and a command that is still
not finite is replaced by a hold of the last good target (counted in ``refused``). Stamps use a monotonic clock.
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
        self.refused = 0                 # commands replaced by a hold (non-finite)
        self.last_target: np.ndarray | None = None
        self._pub = bus.publisher(topics.ROBOT_JOINT_TARGETS.key(robot=robot), block=True)
        bus.subscribe(topics.ROBOT_JOINT_STATES.key(robot=robot), self._on_states)

    def _on_states(self, key: str, msg: JointStates) -> None:
        if tuple(msg.joint_names) != JOINT_NAMES or len(msg.q) != NQ or len(msg.dq) != NQ:
            self.rejected += 1  # a bridge with another joint order or size: ignore, it never becomes ready
            return
        with self._lock:
            self.q, self.dq, self.stamp = np.asarray(msg.q, float), np.asarray(msg.dq, float), time.monotonic()

    def ready(self) -> tuple[bool, str]:
        age = time.monotonic() - self.stamp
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

    def _base(self) -> np.ndarray | None:
        """Where targets start from: the measured joints if finite, else the last published target."""
        q, _ = self.read()
        if np.isfinite(q).all():
            return np.clip(q, *self.limits) if self.limits is not None else q
        return self.last_target

    def command(self, dq: np.ndarray, dt: float, hands_closed: dict[str, bool], grasped=None) -> None:
        base = self._base()
        dq = np.asarray(dq, float)
        if base is None or not np.isfinite(dq).all() or not np.isfinite(dt):
            self.refused += 1
            self.halt()
            return
        target = base + dq * dt
        if self.limits is not None:
            target = np.clip(target, *self.limits)
        if not np.isfinite(target).all():
            self.refused += 1
            self.halt()
            return
        self.last_target = target
        self._pub.put(JointTargets(joint_names=list(JOINT_NAMES), q=target.tolist(), dq=dq.tolist(),
                                   dt=float(dt), hands_closed=dict(hands_closed)))

    def halt(self) -> None:
        """Hold: the measured joints (or the last good target when they are not finite), zero velocity."""
        q = self._base()
        if q is None:
            return  # nothing finite ever measured or sent: nothing safe to publish (the bridge holds on silence)
        self.last_target = q
        self._pub.put(JointTargets(joint_names=list(JOINT_NAMES), q=q.tolist(), dq=[0.0] * NQ, dt=0.0, halt=True))

    def close(self) -> None:
        pass
