"""The controller service: the :class:`.runner.Runner` bound to the bus.

- queryable ``bikvil/controller/<robot>/cmd/*``: Command → Ack / ErrorReply; the operator is the key's last
  chunk (``…/cmd/<operator>``), which the router's access control ties to the sender's certificate;
- subscriber ``bikvil/controller/<robot>/heartbeat/*``: operators' heartbeats (watchdog of the run's operator);
- publisher ``bikvil/controller/<robot>/state``: ControllerState at ``state_rate`` Hz (congestion DROP);
- a control thread at 1/dt Hz (Bi-KAC step, plant command, watchdog).

Loading by task name queries ``bikvil/task/<task>/model`` (TaskModelUpdate or TaskModel).
"""
from __future__ import annotations

import logging
import sys
import threading
import time
from dataclasses import dataclass

from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import Command, Heartbeat
from bikvil_proto.model import TaskModel, TaskModelUpdate
from bikvil_shared import topics
from bikvil_shared.bus import Bus

from .plants import KinematicPlant, Plant
from .robot import Robot
from .runner import Runner, RunnerSettings

log = logging.getLogger("bikvil.controller")


@dataclass
class ServiceSettings:
    """Service settings."""

    #: robot name in the key expressions
    robot: str = "armar6"
    #: plant: kinematic, mujoco or bridge
    plant: str = "kinematic"
    #: state stream rate, Hz (≥ 50)
    state_rate: float = 60.0
    #: timeout of a task-model query, s
    model_timeout: float = 5.0
    #: bridge plant: joint states older than this halt the arms, s
    bridge_timeout: float = 0.2
    #: longest another Python thread (state stream, bus callbacks) holds the interpreter before the control
    #: thread gets it, s (Python's default 5 ms would cost whole periods at 1 kHz; sys.setswitchinterval)
    switch_interval: float = 1e-4
    #: the control loop sleeps until this long before each deadline and then spins on the clock, s: a thread
    #: woken from sleep starts late and on cold caches (bench_controller --realtime 60 at 1 kHz, 2 cores, kinematic
    #: plant: 116 missed deadlines of 59,903 and a 0.41 ms median cycle with 0; 22 of 59,969 and 0.20 ms with
    #: 0.3 ms); costs that share of one core; 0: plain sleep
    spin_before_deadline: float = 3e-4


def make_plant(kind: str, robot: Robot, bus: Bus, robot_name: str, bridge_timeout: float = 0.2) -> Plant:
    if kind == "kinematic":
        return KinematicPlant(robot.lower, robot.upper, robot.home)
    if kind == "mujoco":
        from .mujoco_plant import MujocoPlant
        return MujocoPlant(robot)
    if kind == "bridge":
        from .bridge import BridgePlant
        return BridgePlant(bus, robot_name, state_timeout=bridge_timeout, limits=(robot.lower, robot.upper))
    raise ValueError(f"plant must be kinematic, mujoco or bridge, not {kind!r}")


def sleep_until(deadline: float, spin: float = 0.0) -> float:
    """Sleep until ``deadline`` (perf_counter time, s) of a fixed-rate loop, the last ``spin`` s busy-waiting on
    the clock; a loop that fell behind restarts its schedule from now instead of running a burst of late cycles.
    Returns the deadline in force."""
    delay = deadline - time.perf_counter()
    if delay <= 0:
        return time.perf_counter()
    if delay > spin:
        time.sleep(delay - spin)
    while time.perf_counter() < deadline:
        pass
    return deadline


class ControllerService:
    def __init__(self, bus: Bus, settings: ServiceSettings | None = None, runner_settings: RunnerSettings | None = None):
        self.bus = bus
        self.settings = s = settings or ServiceSettings()
        topics.check_name("robot", s.robot)
        self.robot = Robot()
        self.plant = make_plant(s.plant, self.robot, bus, s.robot, s.bridge_timeout)
        self.runner = Runner(s.robot, self.robot, self.plant, runner_settings, fetch_model=self._fetch_model)
        self._stop = threading.Event()
        sys.setswitchinterval(s.switch_interval)
        self._state_pub = bus.publisher(topics.CONTROLLER_STATE.key(robot=s.robot), block=False)
        bus.queryable(topics.CONTROLLER_CMD.all(robot=s.robot), self._on_cmd)
        bus.subscribe(topics.CONTROLLER_HEARTBEAT.all(robot=s.robot), self._on_heartbeat)
        self._threads = [threading.Thread(target=self._control_loop, name="control", daemon=True),
                         threading.Thread(target=self._state_loop, name="state", daemon=True)]
        for t in self._threads:
            t.start()

    def _fetch_model(self, task: str) -> TaskModel:
        topics.check_name("task", task)
        key = topics.TASK_MODEL.key(task=task)
        # a learner that has just started may not be known to this session yet (its query then ends at once with
        # no reply): ask again until model_timeout has passed
        deadline = time.monotonic() + self.settings.model_timeout
        while True:
            try:
                msg = self.bus.request(key, None, None, timeout=max(deadline - time.monotonic(), 0.1))
                break
            except TimeoutError:
                if time.monotonic() > deadline - 0.2:
                    raise TimeoutError(f"no task model on {key} within {self.settings.model_timeout} s "
                                       "(is the learner running and has it learned this task?)") from None
                time.sleep(0.1)
        if isinstance(msg, TaskModelUpdate):
            return msg.model
        if isinstance(msg, TaskModel):
            return msg
        raise ValueError(f"{key} answered with {type(msg).__name__}, not a task model")

    def _on_cmd(self, key: str, cmd: Command):
        try:
            operator = topics.CONTROLLER_CMD.parse(key)["operator"]
        except ValueError as e:
            return ErrorReply(code="bad_request", message=f"command key: {e}")
        reply = self.runner.handle(cmd, operator)
        log.info("command %s from %s -> %s", cmd.op if cmd else None, operator, getattr(reply, "message", reply))
        if cmd is not None and cmd.op == "set_scene" and isinstance(reply, Ack) and cmd.scene is not None:
            self.bus.put(topics.CONTROLLER_SCENE.key(robot=self.settings.robot), cmd.scene)  # for live views
        return reply

    def _on_heartbeat(self, key: str, hb: Heartbeat) -> None:
        try:
            operator = topics.CONTROLLER_HEARTBEAT.parse(key)["operator"]
        except ValueError:
            log.warning("heartbeat on %s ignored: not a %s key", key, topics.CONTROLLER_HEARTBEAT.pattern)
            return
        self.runner.heartbeat(operator)

    def _control_loop(self) -> None:
        dt = self.runner.settings.dt
        nxt = time.perf_counter()
        while not self._stop.is_set():
            try:
                self.runner.tick()
            except Exception as e:  # never leave the arms moving on a bug
                log.exception("control cycle failed")
                with self.runner.lock:
                    self.plant.halt()     # the cycle itself is broken: no braking ramp to rely on
                    self.runner.v_cmd[:] = 0.0
                    self.runner.state, self.runner.message = "failed", f"control cycle failed: {e}"
            nxt = sleep_until(nxt + dt, self.settings.spin_before_deadline)

    def _state_loop(self) -> None:
        period = 1.0 / self.settings.state_rate
        nxt = time.perf_counter()
        seq = 0
        while not self._stop.is_set():
            try:
                st = self.runner.snapshot()
                st.header.seq = seq
                st.header.source = self.bus.instance
                self._state_pub.put(st)
                seq += 1
            except Exception:
                log.exception("state publish failed")
            nxt = sleep_until(nxt + period)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self.plant.halt()
        self.plant.close()
