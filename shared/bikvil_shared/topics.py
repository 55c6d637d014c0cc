"""Every Zenoh key expression of bikvil, in one place: a typed registry of :class:`Topic` objects.

A topic has a ``pattern`` with named placeholders (``bikvil/demo/{task}/{demo}/frames``), the message
``type`` that travels on it (published, or sent as a query payload), the ``reply`` of a queryable and a
``doc``. Keys are built and parsed only here:

    DEMO_FRAMES.key(task="pour", demo="d1")    # 'bikvil/demo/pour/d1/frames' (names checked)
    DEMO_FRAMES.all()                          # 'bikvil/demo/*/*/frames'
    DEMO_FRAMES.all(task="pour")               # 'bikvil/demo/pour/*/frames'
    DEMO_FRAMES.parse("bikvil/demo/pour/d1/frames")   # {'task': 'pour', 'demo': 'd1'}

``key`` and ``all`` return a :class:`Key` (a ``str``) that remembers its topic, so ``bus.subscribe(key, cb)``
decodes with the topic's type and ``bus.put(key, msg)`` refuses a message of another type.

Placeholders are names of 1-128 characters of [A-Za-z0-9_.-] (:func:`check_name`).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from bikvil_proto.common import Ack, ErrorReply, Progress, ServiceStatus
from bikvil_proto.controller import Command, ControllerState, Heartbeat, JointStates, JointTargets, Scene
from bikvil_proto.demo import DemoInventory, DemoStatus, DemoTrajectory, DemoUpload
from bikvil_proto.model import ModelGraph, TaskModelUpdate
from bikvil_proto.perception import FrameBatch, HandTracks, ObjectTracks, SceneRequest

T = TypeVar("T")

ROOT = "bikvil"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")
_FIELD = re.compile(r"\{([a-z_]+)\}")


def check_name(kind: str, value: str) -> str:
    """A task, demo, robot or service name usable inside a key expression; ValueError otherwise."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(f"{kind} name {value!r} must be 1-128 characters of letters, digits, '_', '.', '-'")
    return value


class Key(str):
    """A key expression built by a :class:`Topic` (``.topic`` tells which)."""

    topic: "Topic | None" = None

    def __new__(cls, value: str, topic: "Topic | None" = None) -> "Key":
        k = super().__new__(cls, value)
        k.topic = topic
        return k


@dataclass(frozen=True)
class Topic(Generic[T]):
    """One kind of key expression: ``pattern`` with ``{name}`` placeholders, its message ``type``, ``doc``."""

    pattern: str
    type: Any
    doc: str
    reply: Any = None            #: queryables: what the answer is
    names: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(_FIELD.findall(self.pattern)))
        rx = "^" + "/".join(f"(?P<{m.group(1)}>[^/]+)" if (m := _FIELD.fullmatch(part)) else re.escape(part)
                            for part in self.pattern.split("/")) + "$"
        object.__setattr__(self, "_rx", re.compile(rx))

    def key(self, **names: str) -> Key:
        """The concrete key; every placeholder given and a valid name (ValueError otherwise)."""
        missing, extra = set(self.names) - set(names), set(names) - set(self.names)
        if missing or extra:
            raise ValueError(f"{self.pattern}: needs {sorted(self.names)}, got {sorted(names)}")
        return Key(self.pattern.format(**{k: check_name(k, v) for k, v in names.items()}), self)

    def all(self, **fixed: str) -> Key:
        """A wildcard key: the ``fixed`` placeholders set (checked), the others ``*``."""
        extra = set(fixed) - set(self.names)
        if extra:
            raise ValueError(f"{self.pattern} has no placeholder {sorted(extra)}")
        vals = {n: check_name(n, fixed[n]) if n in fixed else "*" for n in self.names}
        return Key(self.pattern.format(**vals), self)

    def parse(self, key: str) -> dict[str, str]:
        """Placeholder values of a concrete ``key``; ValueError when it is not a key of this topic."""
        m = self._rx.match(str(key))  # type: ignore[attr-defined]
        if m is None:
            raise ValueError(f"key {key!r} is not a {self.pattern} key")
        out = m.groupdict()
        for k, v in out.items():
            check_name(k, v)
        return out

    def matches(self, key: str) -> bool:
        return self._rx.match(str(key)) is not None  # type: ignore[attr-defined]

    def __str__(self) -> str:
        return self.pattern


# -- the registry --------------------------------------------------------------------------------------------
ALIVE: Topic[None] = Topic(f"{ROOT}/alive/{{service}}/{{instance}}", None,
                           "liveliness token of one service instance (health; `bikvil status` lists them)")
INGEST_UPLOAD: Topic[DemoUpload] = Topic(f"{ROOT}/ingest/upload", DemoUpload,
                                         "query: an upload over Zenoh (bundle zip or trajectory npz)",
                                         reply=Ack | ErrorReply)
DEMO_STATUS: Topic[DemoStatus] = Topic(f"{ROOT}/demo/{{task}}/{{demo}}/status", DemoStatus,
                                       "pipeline stage of a demo, on every change; the only way a failure travels")
DEMO_FRAMES: Topic[FrameBatch] = Topic(f"{ROOT}/demo/{{task}}/{{demo}}/frames", FrameBatch,
                                       "RGB, depth and masks of a demo in batches (ingest → perception)")
DEMO_OBJECTS: Topic[ObjectTracks] = Topic(f"{ROOT}/demo/{{task}}/{{demo}}/objects", ObjectTracks,
                                          "tracked candidate points of every object (tracking → ingest)")
DEMO_HANDS: Topic[HandTracks] = Topic(f"{ROOT}/demo/{{task}}/{{demo}}/hands", HandTracks,
                                      "21 3-D keypoints per hand (handpose or the bundle → ingest)")
DEMO_TRAJECTORY: Topic[DemoTrajectory] = Topic(f"{ROOT}/demo/{{task}}/{{demo}}/trajectory", DemoTrajectory,
                                               "all 3-D trajectories of a demo (ingest → learner)")
TASK_MODEL: Topic[TaskModelUpdate] = Topic(f"{ROOT}/task/{{task}}/model", TaskModelUpdate,
                                           "the task model on every update; a query returns the latest",
                                           reply=TaskModelUpdate | ErrorReply)
TASK_GRAPH: Topic[ModelGraph] = Topic(f"{ROOT}/task/{{task}}/graph", ModelGraph,
                                      "query: the latest model's HMSR graph as SVG (answered by the learner)",
                                      reply=ModelGraph | ErrorReply)
LEARNER_DEMO: Topic[DemoTrajectory] = Topic(f"{ROOT}/learner/demo/{{task}}/{{demo}}", DemoTrajectory,
                                            "query: ingest hands a demo's trajectory to the learner, acked once "
                                            "stored (detail: stored, in_model)", reply=Ack | ErrorReply)
INGEST_RECONCILE: Topic[DemoInventory] = Topic(f"{ROOT}/ingest/reconcile", DemoInventory,
                                               "query: the learner's demos; ingest re-hands the ready ones it lacks",
                                               reply=Ack | ErrorReply)
SERVICE_STATUS: Topic[ServiceStatus] = Topic(f"{ROOT}/status/{{component}}/{{instance}}", ServiceStatus,
                                             "query (no payload): a service's counters and stage latencies",
                                             reply=ServiceStatus)
PROGRESS: Topic[Progress] = Topic(f"{ROOT}/progress/{{service}}/{{task}}/{{job}}", Progress,
                                  "progress of long work of a service on a task (job: the demo, or 'model')")
SCENE_PERCEIVE: Topic[SceneRequest] = Topic(f"{ROOT}/scene/{{task}}/perceive", SceneRequest,
                                           "query: one RGB-D snapshot of a new scene → the task's objects "
                                           "found in it (tracking's scene perception)", reply=Scene | ErrorReply)
CONTROLLER_CMD: Topic[Command] = Topic(f"{ROOT}/controller/{{robot}}/cmd/{{operator}}", Command,
                                       "query: a remote-operation command; the operator is the key's last chunk "
                                       "(the router's access control lets a certificate use only its own name)",
                                       reply=Ack | ErrorReply)
CONTROLLER_STATE: Topic[ControllerState] = Topic(f"{ROOT}/controller/{{robot}}/state", ControllerState,
                                                 "the controller's state at >= 50 Hz")
CONTROLLER_HEARTBEAT: Topic[Heartbeat] = Topic(f"{ROOT}/controller/{{robot}}/heartbeat/{{operator}}", Heartbeat,
                                               "an operator's heartbeat (operator from the key, as for commands); "
                                               "the watchdog halts the arms without the run's operator's")
CONTROLLER_SCENE: Topic[Scene] = Topic(f"{ROOT}/controller/{{robot}}/scene", Scene,
                                       "the scene the controller accepted, on every set_scene (for live views)")
ROBOT_JOINT_TARGETS: Topic[JointTargets] = Topic(f"{ROOT}/robot/{{robot}}/joint_targets", JointTargets,
                                                 "controller → real-robot bridge")
ROBOT_JOINT_STATES: Topic[JointStates] = Topic(f"{ROOT}/robot/{{robot}}/joint_states", JointStates,
                                               "real-robot bridge → controller")

#: every topic of the registry (docs/contract.md lists them)
TOPICS: dict[str, Topic] = {n: t for n, t in dict(globals()).items() if isinstance(t, Topic)}

EVERYTHING = f"{ROOT}/**"
