"""The controller's run-state machine and control cycle, without any I/O (the service binds it to the bus).

States: idle → loaded (a task model) → ready (a scene) → running ⇄ paused → done / stopped / failed;
estop from anywhere → estopped, latched: only ``reset`` leaves it (→ loaded, or idle without a model; the scene
must be set again). A command that does not fit the current state is refused with a message that says the state
and what is allowed; nothing is changed then (validation happens before any change).

Operators: every command and heartbeat comes with the operator who sent it (the service takes it from the key
expression, which the router's access control ties to the sender's certificate — never from a payload field).
The operator who starts a run owns it: only their heartbeats keep it alive and only they may resume it; pause,
stop and estop are open to every operator.

Halting (pause, stop, estop, watchdog, a failure, done): the state changes at once and from the next cycle on
every joint decelerates at its acceleration limit (:func:`.qp.brake`) until it stands, then the plant holds.

Every cycle, before anything reaches the plant: measured q and dq finite, the command finite and inside the
position, velocity and acceleration limits (:mod:`.validate`) — otherwise halt, state ``failed`` with the reason.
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
from .qp import QPError, brake
from .robot import JOINT_NAMES, SIDES, Robot
from .scene import SceneError, Workspace, build_world
from .taskplan import PlanError
from .validate import check_command, check_cycle, first_nonfinite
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
    "estopped": {"reset"},
}


@dataclass
class RunnerSettings:
    """Control loop and safety settings."""

    #: control period, s (100 Hz; the bench runs 1 kHz)
    dt: float = 0.01
    #: halt the arms when the run's operator's heartbeat is older than this while running, s
    heartbeat_timeout: float = 0.08
    #: require a heartbeat to run at all (False: no watchdog, e.g. unattended batch runs)
    watchdog: bool = True
    #: what a scene may contain (workspace box, largest scale)
    workspace: Workspace = field(default_factory=Workspace)
    bikac: BiKACSettings = field(default_factory=BiKACSettings)


def refuse(code: str, message: str) -> ErrorReply:
    return ErrorReply(code=code, message=message)


class Runner:
    """State machine + Bi-KAC + plant. Thread-safe: commands and :meth:`tick` may come from different threads.

    ``clock``: a monotonic clock (s) for the watchdog — a wall clock stepped backwards would disable it."""

    def __init__(self, robot_name: str, robot: Robot, plant: Plant, settings: RunnerSettings | None = None,
                 fetch_model: Callable[[str], TaskModel] | None = None, clock: Callable[[], float] = time.monotonic):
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
        self._prepared: tuple | None = None      # (world, controller) built by set_scene, used by start
        self.message = ""
        self.heartbeats: dict[str, float] = {}   # operator → last heartbeat (clock)
        self.run_operator = ""
        self.halted_at = 0.0
        self.last = None
        self.v_cmd = np.zeros(len(JOINT_NAMES))  # joint velocities commanded last (acceleration limits, halts)
        self.hands = {s: False for s in SIDES}
        self.lock = threading.RLock()
        self.plant.reset(robot.home)

    # -- commands --------------------------------------------------------------------------------
    def heartbeat(self, operator: str = "local") -> None:
        self.heartbeats[operator] = self.clock()

    @property
    def last_heartbeat(self) -> float:
        """The run's operator's last heartbeat (any operator's latest when no run is owned)."""
        if self.run_operator:
            return self.heartbeats.get(self.run_operator, 0.0)
        return max(self.heartbeats.values(), default=0.0)

    def _fresh(self, operator: str) -> bool:
        return self.clock() - self.heartbeats.get(operator, -np.inf) <= self.settings.heartbeat_timeout

    def handle(self, cmd: Command | None, operator: str = "local") -> Ack | ErrorReply:
        """Answer one command of ``operator`` (Ack or ErrorReply); see :data:`ALLOWED`."""
        if cmd is None:
            return refuse("bad_request", "empty command: send a controller.command.v2 message with an op")
        if cmd.op == "load" and cmd.model is None and cmd.task:
            with self.lock:
                if "load" not in ALLOWED[self.state]:
                    return self._wrong_state("load")
            fetched = self._fetch(cmd.task)   # a bus query: outside the lock (the control loop keeps running)
            if isinstance(fetched, ErrorReply):
                return fetched
            cmd = Command(op="load", model=fetched, task=cmd.task)
        if cmd.op == "set_scene":   # building the world and the controller takes ms: outside the lock
            return self._set_scene(cmd, operator)
        if cmd.op == "start":       # a simulator rebuilds its world: outside the lock too
            return self._start(cmd, operator)
        with self.lock:
            op = cmd.op
            if op == "status":
                return Ack(message=f"state {self.state}", detail=self.status_detail())
            if op == "estop":
                prev = self.state
                self._halt("estopped", f"emergency stop by {operator} (was {prev}); latched until reset")
                return Ack(message=self.message, detail=self.status_detail())
            if op not in ALLOWED[self.state]:
                return self._wrong_state(op)
            return getattr(self, f"_cmd_{op}")(cmd, operator)

    def _wrong_state(self, op: str) -> ErrorReply:
        allowed = ", ".join(sorted(ALLOWED[self.state] | {"status", "estop"}))
        if self.state == "estopped":
            return refuse("estopped", f"cannot {op}: {self.message}; send reset first (allowed: {allowed})")
        if op == "start" and self.model is None:
            return refuse("no_model", f"cannot start in state {self.state!r}: no task model is loaded "
                                      f"(load one, then set_scene); allowed: {allowed}")
        if op == "start" and self.scene is None:
            return refuse("no_scene", f"cannot start in state {self.state!r}: no scene is set for task "
                                      f"{self.model.task!r} (set_scene first); allowed: {allowed}")
        return refuse("wrong_state", f"cannot {op} in state {self.state!r}; allowed: {allowed}")

    def _fetch(self, task: str) -> TaskModel | ErrorReply:
        if self.fetch_model is None:
            return refuse("unavailable", "loading by task name needs the bus (no model source configured)")
        try:
            return self.fetch_model(task)
        except (TimeoutError, RuntimeError, ValueError) as e:
            return refuse("not_found", f"could not fetch the model of task {task!r}: {e}")

    def _cmd_load(self, cmd: Command, operator: str) -> Ack | ErrorReply:
        model = cmd.model
        if model is None:
            return refuse("bad_request", "load needs a model or a task name (Command.model / Command.task)")
        bad = first_nonfinite(model, "model")
        if bad:
            return refuse("bad_model", f"task model {model.task!r}: {bad} (every number must be finite)")
        if not any(e.kind == "grasp" for e in model.edges):
            return refuse("bad_model", f"task model {model.task!r} has no grasp edge: no hand has anything to move")
        self.model, self.scene, self.controller, self._prepared = model, None, None, None
        self.state, self.message = "loaded", f"loaded task {model.task!r} (by {operator})"
        return Ack(message=self.message, detail={"task": model.task, "edges": len(model.edges)})

    def _set_scene(self, cmd: Command, operator: str) -> Ack | ErrorReply:
        """Validate and prepare the scene without holding the lock (the control loop keeps its period), then
        commit it if nothing changed meanwhile."""
        with self.lock:
            if "set_scene" not in ALLOWED[self.state]:
                return self._wrong_state("set_scene")
            model = self.model
        if cmd.scene is None:
            return refuse("bad_request", "set_scene needs Command.scene")
        bad = first_nonfinite(cmd.scene, "scene")
        if bad:
            return refuse("bad_scene", f"{bad} (every number must be finite)")
        try:
            world = build_world(cmd.scene, self.settings.workspace)
            c = BiKAC(self.robot, model, world, self.settings.bikac)   # validates the model against the scene
        except (SceneError, PlanError, VMPError, ValueError) as e:
            return refuse("bad_scene", f"scene does not fit task {model.task!r}: {e}")
        with self.lock:
            if "set_scene" not in ALLOWED[self.state] or self.model is not model:
                return refuse("wrong_state", f"the controller changed to state {self.state!r} while the scene was "
                                             f"checked; nothing was set")
            return self._commit_scene(cmd, operator, world, c)

    def _commit_scene(self, cmd: Command, operator: str, world, c: BiKAC) -> Ack:
        self.scene = cmd.scene
        self.controller, self._prepared = None, (world, c)
        self.state, self.message = "ready", f"scene with {len(cmd.scene.objects)} objects (by {operator})"
        return Ack(message=self.message, detail={"objects": [o.name for o in cmd.scene.objects]})

    def _start(self, cmd: Command, operator: str) -> Ack | ErrorReply:
        """Checks under the lock; the plant's world (a MuJoCo rebuild takes up to a second) set without it, so
        the control loop keeps its period; then the run starts if nothing changed meanwhile."""
        with self.lock:
            if "start" not in ALLOWED[self.state]:
                return self._wrong_state("start")
            if self.settings.watchdog and not self._fresh(operator):
                key = topics.CONTROLLER_HEARTBEAT.key(robot=self.robot_name, operator=operator)
                return refuse("no_heartbeat", f"no heartbeat of operator {operator!r} within "
                                              f"{self.settings.heartbeat_timeout} s on {key}: start it first")
            if self.braking:
                return refuse("braking", "the arms are still braking from the last run; start once they stand")
            ok, why = self.plant.ready() if hasattr(self.plant, "ready") else (True, "")
            if not ok:
                return refuse("plant_not_ready", why)
            scene, prepared = self.scene, self._prepared
            world, c = prepared if prepared else (None, None)
        if c is None:
            world = build_world(scene, self.settings.workspace)
            c = BiKAC(self.robot, self.model, world, self.settings.bikac)
        if hasattr(self.plant, "set_world"):
            self.plant.set_world(world, scene)   # the loop does not touch the plant: not running, not braking
        with self.lock:
            if self.state != "ready" or self.scene is not scene or self.braking:
                return refuse("wrong_state", f"the controller changed to state {self.state!r} while starting; "
                                             f"nothing was started")
            if self.settings.watchdog and not self._fresh(operator):
                return refuse("no_heartbeat", f"the heartbeat of operator {operator!r} stopped while starting")
            self._prepared = None
            self.controller = c
            self.run_operator = operator
            self.halted_at = 0.0
            self.state, self.message = "running", f"running {self.model.task!r} (operator {operator})"
            return Ack(message=self.message, detail={"operator": operator})

    def _cmd_pause(self, cmd: Command, operator: str) -> Ack:
        self._halt("paused", f"paused by {operator}")
        return Ack(message=self.message)

    def _cmd_resume(self, cmd: Command, operator: str) -> Ack | ErrorReply:
        if operator != self.run_operator:
            return refuse("not_owner", f"the run was started by operator {self.run_operator!r}: only they may "
                                       f"resume it (pause, stop and estop are open to every operator)")
        if self.settings.watchdog and not self._fresh(operator):
            return refuse("no_heartbeat", f"no heartbeat of operator {operator!r}: cannot resume without a "
                                          f"watching operator")
        self.halted_at = 0.0
        self.state, self.message = "running", f"resumed by {operator}"
        return Ack(message=self.message)

    def _cmd_stop(self, cmd: Command, operator: str) -> Ack:
        self._halt("stopped", f"stopped by {operator}")
        return Ack(message=self.message)

    def _cmd_reset(self, cmd: Command, operator: str) -> Ack | ErrorReply:
        if self.braking:
            return refuse("braking", "the arms are still braking; reset once they stand")
        self.scene, self.controller, self._prepared, self.run_operator = None, None, None, ""
        self.state = "loaded" if self.model is not None else "idle"
        self.message = f"emergency stop reset by {operator}; set the scene again to start"
        return Ack(message=self.message, detail=self.status_detail())

    # -- the cycle -------------------------------------------------------------------------------
    @property
    def braking(self) -> bool:
        return bool(np.any(self.v_cmd != 0.0))

    def _halt(self, state: str, message: str) -> None:
        """Leave running: the arms brake from the next cycle on (:meth:`tick`)."""
        self.state, self.message = state, message
        if not self.halted_at:
            self.halted_at = self.clock()
        if not self.braking:
            self.plant.halt()

    def _fail(self, why: str) -> None:
        self._halt("failed", f"{why}; arms halted")

    def _brake(self) -> None:
        """One period of the halt: decelerate at the acceleration limit; hold once every joint stands."""
        dt = self.settings.dt
        v = brake(self.v_cmd, self.robot.amax, dt)
        grasped = self.controller.grasped() if self.controller is not None else None
        self.plant.command(v, dt, self.hands, grasped)
        self.v_cmd = v
        if not self.braking:
            self.plant.halt()

    def tick(self) -> None:
        """One control period: watchdog, checks, Bi-KAC step, plant command (braking when not running)."""
        with self.lock:
            if self.state != "running":
                if self.braking:
                    self._brake()
                return
            now = self.clock()
            if self.settings.watchdog and now - self.last_heartbeat > self.settings.heartbeat_timeout:
                self._halt("paused", f"watchdog: no heartbeat of operator {self.run_operator!r} for "
                                     f"{now - self.last_heartbeat:.3f} s (timeout {self.settings.heartbeat_timeout}"
                                     f" s); arms halted")
                self._brake()
                return
            ok, why = self.plant.ready() if hasattr(self.plant, "ready") else (True, "")
            if not ok:
                self._fail(f"plant: {why}")
                self._brake()
                return
            q, dq = self.plant.read()
            why = check_cycle(q, dq, JOINT_NAMES)
            if why:
                self._fail(why)
                self._brake()
                return
            sync_objects(self.controller, self.plant)
            dt = self.settings.dt
            try:
                res = self.controller.step(q, dt, v_prev=self.v_cmd)
            except QPError as e:
                self._fail(f"QP: {e}")
                self._brake()
                return
            rb = self.robot
            why = check_command(q, res.dq, self.v_cmd, dt, rb.lower, rb.upper, rb.vmax, rb.amax, JOINT_NAMES)
            if why:
                self._fail(why)
                self._brake()
                return
            self.plant.command(res.dq, dt, res.hands_closed, self.controller.grasped())
            self.v_cmd = np.asarray(res.dq, dtype=float).copy()
            self.hands = dict(res.hands_closed)
            self.last = res
            if res.failed:
                self._fail(res.failed)
            elif res.done:
                self._halt("done", f"task {self.model.task!r} done")

    def status_detail(self) -> dict:
        return {"state": self.state, "task": self.model.task if self.model else "", "message": self.message,
                "progress": self.last.progress if self.last else 0.0, "plant": self.plant.name,
                "operator": self.run_operator, "braking": self.braking}

    def snapshot(self) -> ControllerState:
        """The state message for the stream."""
        with self.lock:
            q, dq = self.plant.read()
            tcp = self.robot.fk(q) if np.isfinite(q).all() else {}
            res = self.last
            objs = {}
            if self.controller is not None:
                objs = {n: o.pose.ravel().tolist() for n, o in self.controller.world.objects.items()}
            return ControllerState(
                robot=self.robot_name, state=self.state, task=self.model.task if self.model else "",
                plant=self.plant.name, t=self.controller.t if self.controller else 0.0,
                joint_names=list(JOINT_NAMES), q=q.tolist(), dq=dq.tolist(),
                tcp={s: T.ravel().tolist() for s, T in tcp.items()},
                hands_closed=dict(res.hands_closed) if res else {s: False for s in SIDES},
                phase=dict(res.phase) if res else {}, errors=dict(res.errors) if res else {},
                progress=res.progress if res else 0.0, message=self.message, halted_at=self.halted_at,
                last_heartbeat=self.last_heartbeat, objects=objs, operator=self.run_operator)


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
