"""The controller's run-state machine and control cycle, without any I/O (the service binds it to the bus).

States: idle → loaded (a task model) → ready (a scene) → running ⇄ paused → done / stopped / failed;
estop from anywhere → estopped. A command that does not fit the current state is refused with a message
that says the state and what is allowed; nothing is changed then (validation happens before any change).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import Command, ControllerState, Scene
from bikvil_proto.model import TaskModel
from bikvil_shared import topics

from .bikac import BiKAC, BiKACSettings
from .plants import Plant
from .robot import JOINT_NAMES, SIDES, Robot
from .scene import SceneError, build_world
from .taskplan import PlanError
from .vmp import VMPError

#: which commands each state accepts (status and estop always)
ALLOWED = {
    "idle": {"load"},
    "loaded": {"load", "set_scene"},
    "ready": {"load", "set_scene", "start"},
    "running": {"pause", "stop"},
    "paused": {"resume", "stop"},
    "done": {"load", "set_scene"},
    "stopped": {"load", "set_scene"},
    "failed": {"load", "set_scene"},
    "estopped": {"load", "set_scene"},
}


@dataclass
class RunnerSettings:
    """Control loop and safety settings."""

    #: control period, s (100 Hz)
    dt: float = 0.01
    #: halt the arms when the operator's heartbeat is older than this while running, s
    heartbeat_timeout: float = 0.08
    #: require a heartbeat to run at all (False: no watchdog, e.g. unattended batch runs)
    watchdog: bool = True
    bikac: BiKACSettings = field(default_factory=BiKACSettings)


def refuse(code: str, message: str) -> ErrorReply:
    return ErrorReply(code=code, message=message)


class Runner:
    """State machine + Bi-KAC + plant. Thread-safe: commands and :meth:`tick` may come from different threads."""

    def __init__(self, robot_name: str, robot: Robot, plant: Plant, settings: RunnerSettings | None = None,
                 fetch_model: Callable[[str], TaskModel] | None = None, clock: Callable[[], float] = time.time):
        self.robot_name = robot_name
        self.robot = robot
        self.plant = plant
        self.settings = settings or RunnerSettings()
        self.fetch_model = fetch_model
        self.clock = clock
        self.state = "idle"
        self.model: TaskModel | None = None
        self.scene: Scene | None = None
        self.controller: BiKAC | None = None
        self.message = ""
        self.last_heartbeat = 0.0
        self.halted_at = 0.0
        self.last = None
        self.lock = threading.RLock()
        self.plant.reset(robot.home)

    # -- commands --------------------------------------------------------------------------------
    def heartbeat(self) -> None:
        self.last_heartbeat = self.clock()

    def handle(self, cmd: Command | None) -> Ack | ErrorReply:
        """Answer one command (Ack or ErrorReply); see :data:`ALLOWED`."""
        if cmd is None:
            return refuse("bad_request", "empty command: send a controller.command.v1 message with an op")
        if cmd.op == "load" and cmd.model is None and cmd.task:
            with self.lock:
                if "load" not in ALLOWED[self.state]:
                    return self._wrong_state("load")
            fetched = self._fetch(cmd.task)   # a bus query: outside the lock (the control loop keeps running)
            if isinstance(fetched, ErrorReply):
                return fetched
            cmd = Command(op="load", model=fetched, task=cmd.task, operator=cmd.operator)
        with self.lock:
            op = cmd.op
            if op == "status":
                return Ack(message=f"state {self.state}", detail=self.status_detail())
            if op == "estop":
                self.plant.halt()
                self.halted_at = self.clock()
                prev, self.state = self.state, "estopped"
                self.message = f"emergency stop by {cmd.operator or 'operator'} (was {prev})"
                return Ack(message=self.message, detail=self.status_detail())
            if op not in ALLOWED[self.state]:
                return self._wrong_state(op)
            return getattr(self, f"_cmd_{op}")(cmd)

    def _wrong_state(self, op: str) -> ErrorReply:
        allowed = sorted(ALLOWED[self.state] | {"status", "estop"})
        return refuse("wrong_state", f"cannot {op} in state {self.state!r}; allowed: {', '.join(allowed)}")

    def _fetch(self, task: str) -> TaskModel | ErrorReply:
        if self.fetch_model is None:
            return refuse("unavailable", "loading by task name needs the bus (no model source configured)")
        try:
            return self.fetch_model(task)
        except (TimeoutError, RuntimeError, ValueError) as e:
            return refuse("not_found", f"could not fetch the model of task {task!r}: {e}")

    def _cmd_load(self, cmd: Command) -> Ack | ErrorReply:
        model = cmd.model
        if model is None:
            return refuse("bad_request", "load needs a model or a task name (Command.model / Command.task)")
        if not any(e.kind == "grasp" for e in model.edges):
            return refuse("bad_model", f"task model {model.task!r} has no grasp edge: no hand has anything to move")
        self.model, self.scene, self.controller = model, None, None
        self.state, self.message = "loaded", f"loaded task {model.task!r}"
        return Ack(message=self.message, detail={"task": model.task, "edges": len(model.edges)})

    def _cmd_set_scene(self, cmd: Command) -> Ack | ErrorReply:
        if cmd.scene is None:
            return refuse("bad_request", "set_scene needs Command.scene")
        try:
            world = build_world(cmd.scene)
            BiKAC(self.robot, self.model, world, self.settings.bikac)   # validates the model against the scene
        except (SceneError, PlanError, VMPError, ValueError) as e:
            return refuse("bad_scene", f"scene does not fit task {self.model.task!r}: {e}")
        self.scene = cmd.scene
        self.controller = None
        self.state, self.message = "ready", f"scene with {len(cmd.scene.objects)} objects"
        return Ack(message=self.message, detail={"objects": [o.name for o in cmd.scene.objects]})

    def _cmd_start(self, cmd: Command) -> Ack | ErrorReply:
        if self.settings.watchdog and self.clock() - self.last_heartbeat > self.settings.heartbeat_timeout:
            return refuse("no_heartbeat", f"no operator heartbeat within {self.settings.heartbeat_timeout} s on "
                                          f"{topics.CONTROLLER_HEARTBEAT.key(robot=self.robot_name)}: start it first")
        ok, why = self.plant.ready() if hasattr(self.plant, "ready") else (True, "")
        if not ok:
            return refuse("plant_not_ready", why)
        world = build_world(self.scene)
        if hasattr(self.plant, "set_world"):
            self.plant.set_world(world, self.scene)
        self.controller = BiKAC(self.robot, self.model, world, self.settings.bikac)
        self.halted_at = 0.0
        self.state, self.message = "running", f"running {self.model.task!r}"
        return Ack(message=self.message)

    def _cmd_pause(self, cmd: Command) -> Ack:
        self.plant.halt()
        self.state, self.message = "paused", f"paused by {cmd.operator or 'operator'}"
        return Ack(message=self.message)

    def _cmd_resume(self, cmd: Command) -> Ack | ErrorReply:
        if self.settings.watchdog and self.clock() - self.last_heartbeat > self.settings.heartbeat_timeout:
            return refuse("no_heartbeat", "no operator heartbeat: cannot resume without a watching operator")
        self.halted_at = 0.0
        self.state, self.message = "running", "resumed"
        return Ack(message=self.message)

    def _cmd_stop(self, cmd: Command) -> Ack:
        self.plant.halt()
        self.state, self.message = "stopped", f"stopped by {cmd.operator or 'operator'}"
        return Ack(message=self.message)

    # -- the cycle -------------------------------------------------------------------------------
    def tick(self) -> None:
        """One control period: watchdog, Bi-KAC step, plant command (only while running)."""
        with self.lock:
            if self.state != "running":
                return
            now = self.clock()
            if self.settings.watchdog and now - self.last_heartbeat > self.settings.heartbeat_timeout:
                self.plant.halt()
                self.halted_at = now
                self.state = "paused"
                self.message = (f"watchdog: no heartbeat for {now - self.last_heartbeat:.3f} s "
                                f"(timeout {self.settings.heartbeat_timeout} s); arms halted")
                return
            ok, why = self.plant.ready() if hasattr(self.plant, "ready") else (True, "")
            if not ok:
                self.plant.halt()
                self.halted_at = now
                self.state, self.message = "failed", f"plant: {why}; arms halted"
                return
            q, _ = self.plant.read()
            sync_objects(self.controller, self.plant)
            res = self.controller.step(q, self.settings.dt)
            self.plant.command(res.dq, self.settings.dt, res.hands_closed, self.controller.grasped())
            self.last = res
            if res.failed:
                self.plant.halt()
                self.state, self.message = "failed", res.failed
            elif res.done:
                self.plant.halt()
                self.state, self.message = "done", f"task {self.model.task!r} done"

    def status_detail(self) -> dict:
        return {"state": self.state, "task": self.model.task if self.model else "", "message": self.message,
                "progress": self.last.progress if self.last else 0.0, "plant": self.plant.name}

    def snapshot(self) -> ControllerState:
        """The state message for the stream."""
        with self.lock:
            q, dq = self.plant.read()
            tcp = self.robot.fk(q)
            res = self.last
            objs = {}
            if self.controller is not None:
                objs = {n: o.pose.ravel().tolist() for n, o in self.controller.world.objects.items()}
            return ControllerState(
                robot=self.robot_name, state=self.state, task=self.model.task if self.model else "",
                plant=self.plant.name, t=self.controller.t if self.controller else 0.0,
                joint_names=list(JOINT_NAMES), q=q.tolist(), dq=dq.tolist(),
                tcp={s: tcp[s].ravel().tolist() for s in SIDES},
                hands_closed=dict(res.hands_closed) if res else {s: False for s in SIDES},
                phase=dict(res.phase) if res else {}, errors=dict(res.errors) if res else {},
                progress=res.progress if res else 0.0, message=self.message, halted_at=self.halted_at,
                last_heartbeat=self.last_heartbeat, objects=objs)


def sync_objects(c: BiKAC, plant: Plant) -> None:
    """Objects no hand holds take the simulator's ground-truth pose (a stand-in for perception)."""
    if hasattr(plant, "object_pose"):
        for name, o in c.world.objects.items():
            if o.held_by is None and name in getattr(plant, "objects", ()):
                c.world.set_pose(name, plant.object_pose(name))


def run_offline(robot: Robot, model: TaskModel, world, plant: Plant, settings: BiKACSettings | None = None,
                dt: float = 0.01, max_time: float = 60.0, on_step: Callable | None = None) -> BiKAC:
    """Run one reproduction to the end without the bus (tests, benchmarks); returns the controller."""
    c = BiKAC(robot, model, world, settings)
    plant.reset(robot.home)
    if hasattr(plant, "set_world"):
        plant.set_world(world, None)
    while c.t < max_time:
        q, _ = plant.read()
        sync_objects(c, plant)
        res = c.step(q, dt)
        plant.command(res.dq, dt, res.hands_closed, c.grasped())
        if on_step is not None:
            on_step(c, res, plant)
        if res.done or res.failed:
            break
    return c
