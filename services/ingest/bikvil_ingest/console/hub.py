"""The console's bus side: turns bus messages into page events, keeps revision histories, sends heartbeats.

Events (JSON objects with a ``kind``), pushed to every open page (``/v1/console/events``, server-sent events):

- ``demo``  {task, demo, stage, message}                     ← ``bikvil/demo/*/*/status``
- ``model`` {task, revision, n_demos, diff}                  ← ``bikvil/task/*/model``
- ``progress`` {service, task, job, stage, done, total}      ← ``bikvil/progress/**``
- ``state`` {robot, state, phase, errors, progress, links, keypoints, …} ← ``bikvil/controller/*/state``,
  at most ``state_hz`` per robot; ``links``: every URDF link's pose (16 numbers, row-major, base frame) by
  forward kinematics of the joint state (:mod:`bikvil_shared.urdf`); ``keypoints``: each object's current
  keypoints (base frame, m) from the scene the controller accepted (``bikvil/controller/*/scene``);
  ``constraints``: polylines of the task model's constraints in their masters' current frames
- ``resync`` {}: the page fell behind (its queue overflowed) and should reload its view.

Heartbeats: while a page holds a robot's lease (renewed by ``POST …/heartbeat``), a thread publishes a Heartbeat
at ``heartbeat_hz``; the lease runs out ``heartbeat_lease_s`` after the last renewal, so the controller's watchdog
halts the arms when the page is closed or frozen.
"""
from __future__ import annotations

import asyncio
import json
import logging
import threading
import time
from collections import deque
from pathlib import Path

import msgspec

from bikvil_proto import Progress
from bikvil_proto.controller import ControllerState, Heartbeat, Scene
from bikvil_proto.demo import DemoStatus
from bikvil_proto.model import TaskModelUpdate
from bikvil_shared import topics, urdf
from bikvil_shared.bus import Bus
from bikvil_shared.files import atomic_write
from bikvil_shared.foxglove import FoxgloveChannels, robot_model

from .settings import ConsoleSettings

log = logging.getLogger("bikvil.ingest.console")


def controller_key(topic: topics.Topic, robot: str, operator: str) -> topics.Key:
    """The key of a per-robot controller topic (with the operator when the topic names one)."""
    names = {"robot": robot}
    if "operator" in topic.names:
        names["operator"] = operator
    return topic.key(**names)


class Hub:
    """Bus subscriptions → events for pages; heartbeat leases; revision history (kept in ``store_dir``)."""

    def __init__(self, bus: Bus | None, settings: ConsoleSettings, store_dir: Path):
        self.bus = bus
        self.s = settings
        self.dir = Path(store_dir) / "console"
        self._clients: set[tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = set()
        self._lock = threading.Lock()
        self._last_state: dict[str, float] = {}
        self.states: dict[str, dict] = {}
        self.views = FoxgloveChannels()     # scenes per robot, models per task (keypoints, constraints)
        self.leases: dict[str, float] = {}
        self._revisions: dict[str, deque] = {}
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, name="console-heartbeat", daemon=True)
        self._pubs: dict[str, object] = {}

    def start(self) -> "Hub":
        if self.bus is None:
            return self
        self.bus.subscribe(topics.DEMO_STATUS, self._on_status)
        self.bus.subscribe(topics.TASK_MODEL, self._on_model)
        self.bus.subscribe(topics.PROGRESS, self._on_progress)
        self.bus.subscribe(topics.CONTROLLER_STATE, self._on_state)
        self.bus.subscribe(topics.CONTROLLER_SCENE, self._on_scene)
        self._beat.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    # -- pages ------------------------------------------------------------------------------------------
    def attach(self) -> asyncio.Queue:
        q: asyncio.Queue = asyncio.Queue(maxsize=self.s.client_queue)
        with self._lock:
            self._clients.add((asyncio.get_running_loop(), q))
        return q

    def detach(self, q: asyncio.Queue) -> None:
        with self._lock:
            self._clients = {c for c in self._clients if c[1] is not q}

    def emit(self, event: dict) -> None:
        data = json.dumps(event, allow_nan=False)
        with self._lock:
            clients = list(self._clients)
        for loop, q in clients:
            loop.call_soon_threadsafe(_offer, q, data)

    # -- bus callbacks ----------------------------------------------------------------------------------
    def _on_status(self, key: str, msg: DemoStatus) -> None:
        self.emit({"kind": "demo", "task": msg.task, "demo": msg.demo, "stage": msg.stage, "message": msg.message})

    def _on_progress(self, key: str, msg: Progress) -> None:
        try:
            names = topics.PROGRESS.parse(key)
        except ValueError:
            return
        self.emit({"kind": "progress", **names, "stage": msg.stage, "done": _finite(msg.done),
                   "total": _finite(msg.total), "message": msg.message})

    def _on_model(self, key: str, msg: TaskModelUpdate) -> None:
        task = msg.model.task
        self.views.models[task] = msg
        entry = {"revision": msg.revision, "n_demos": msg.model.n_demos, "time": time.time(),
                 "diff": msgspec.to_builtins(msg.diff)}
        hist = self.revisions(task)
        if hist and hist[-1]["revision"] >= msg.revision:
            return
        self._save(task, [*hist, entry][-self.s.revisions_kept:])   # on disk before it is visible
        hist.append(entry)
        self.emit({"kind": "model", "task": task, **entry})

    def _on_scene(self, key: str, msg: Scene) -> None:
        self.views.scenes[topics.CONTROLLER_SCENE.parse(key)["robot"]] = msg

    def _on_state(self, key: str, st: ControllerState) -> None:
        now = time.monotonic()
        if now - self._last_state.get(st.robot, 0.0) < 1.0 / self.s.state_hz:
            return
        self._last_state[st.robot] = now
        ev = state_event(st, self.views)
        self.states[st.robot] = ev
        self.emit(ev)

    # -- revision history -------------------------------------------------------------------------------
    def revisions(self, task: str) -> deque:
        topics.check_name("task", task)
        if task not in self._revisions:
            d: deque = deque(maxlen=self.s.revisions_kept)
            f = self.dir / f"revisions_{task}.json"
            try:
                d.extend(json.loads(f.read_text()))
            except FileNotFoundError:
                pass
            except (ValueError, OSError) as e:
                log.warning("revision history %s unreadable (%s); starting afresh", f, e)
            self._revisions[task] = d
        return self._revisions[task]

    def _save(self, task: str, entries: list[dict]) -> None:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            atomic_write(self.dir / f"revisions_{task}.json", json.dumps(entries).encode())
        except OSError as e:
            log.warning("could not keep the revision history of %s: %s", task, e)

    # -- heartbeats -------------------------------------------------------------------------------------
    def renew(self, robot: str) -> float:
        """Keep ``robot``'s heartbeat going for ``heartbeat_lease_s``; returns the lease's end (monotonic s)."""
        topics.check_name("robot", robot)
        end = time.monotonic() + self.s.heartbeat_lease_s
        self.leases[robot] = end
        return end

    def release(self, robot: str) -> None:
        self.leases.pop(robot, None)

    def _heartbeats(self) -> None:
        period = 1.0 / self.s.heartbeat_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            for robot, end in list(self.leases.items()):
                if end < now:
                    continue
                try:
                    if robot not in self._pubs:
                        self._pubs[robot] = self.bus.publisher(
                            controller_key(topics.CONTROLLER_HEARTBEAT, robot, self.s.operator), block=False)
                    self._pubs[robot].put(Heartbeat())  # the operator is in the key
                except Exception:  # noqa: BLE001 - the next beat tries again
                    log.exception("heartbeat for %s failed", robot)
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                nxt = time.monotonic()


def _offer(q: asyncio.Queue, data: str) -> None:
    try:
        q.put_nowait(data)
    except asyncio.QueueFull:
        while not q.empty():
            q.get_nowait()
        q.put_nowait(json.dumps({"kind": "resync"}))


def _finite(x: float) -> float | None:
    return float(x) if x == x and abs(x) != float("inf") else None


def state_event(st: ControllerState, views: FoxgloveChannels) -> dict:
    """A ControllerState as a page event: the state, the URDF link poses and the objects' keypoints."""
    robot, _ = robot_model()
    links = {n: [round(float(v), 5) for v in T.ravel()]
             for n, T in robot.link_poses(urdf.armar_q(st.joint_names, st.q)).items()}
    kp = views.keypoints(st)
    kps = {n: [[round(float(v), 4) for v in p] for p in pts] for n, pts in kp.items()}
    lines = [[[round(p[k], 4) for k in "xyz"] for p in ln["points"]] for ln in views.constraint_lines(st.task, kp)]
    return {"kind": "state", "robot": st.robot, "state": st.state, "task": st.task, "plant": st.plant,
            "t": _finite(st.t), "phase": dict(st.phase), "errors": {k: _finite(v) for k, v in st.errors.items()},
            "progress": _finite(st.progress), "message": st.message, "halted_at": _finite(st.halted_at),
            "last_heartbeat": _finite(st.last_heartbeat), "hands_closed": dict(st.hands_closed),
            "operator": getattr(st, "operator", ""),
            "tcp": {k: [_finite(v) for v in T] for k, T in st.tcp.items()},
            "objects": {k: [_finite(v) for v in T] for k, T in st.objects.items()},
            "dq_max": max((abs(v) for v in st.dq if v == v), default=0.0), "links": links, "keypoints": kps,
            "constraints": lines}
