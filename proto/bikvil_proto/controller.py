"""Controller messages: scenes, remote-operation commands, the state stream, heartbeats, and the joint
targets/states exchanged with a real-robot bridge.

Poses are 4×4 homogeneous transforms as 16 numbers, row-major. Joint vectors follow ``joint_names``
(the controller's joint order: torso, left Cla1..Wri2, right Cla1..Wri2).
"""
from __future__ import annotations

from typing import Literal, Optional

import msgspec

from .common import Header, Message, NDArray
from .model import TaskModel

CommandOp = Literal["load", "set_scene", "start", "pause", "resume", "stop", "estop", "reset", "status"]
RunState = Literal["idle", "loaded", "ready", "running", "paused", "done", "stopped", "estopped", "failed"]


#: the synthetic world's table frame (z up, table top z = 0, the demonstrator at y ≈ −0.4 m facing +y) seen
#: from the robot standing where the demonstrator stood: base x = world y, base y = −world x, table top 0.8 m
DEFAULT_BASE_FROM_WORLD = (0.0, 1.0, 0.0, 0.3, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.8, 0.0, 0.0, 0.0, 1.0)


class SceneObject(msgspec.Struct, kw_only=True):
    """One object of a new scene.

    ``pose``: object → world (16 numbers, row-major); its keypoints either ``points`` (P, 3) in the object
    frame, in correspondence with the learned object (e.g. from perception), or a synthetic instance of
    ``category`` drawn with ``instance_seed`` (bikvil_shared.objects); ``scale`` multiplies the points.
    ``grasp_point``: where a hand takes it (object frame, m) when the task model has no learned grasp.
    """

    name: str
    category: str
    pose: list[float]
    instance_seed: Optional[int] = None
    points: Optional[NDArray] = None
    scale: float = 1.0
    grasp_point: Optional[list[float]] = None


class Scene(Message, tag="controller.scene.v1"):
    """A scene to reproduce a task in; ``base_from_world``: world → robot base (16 numbers, row-major)."""

    objects: list[SceneObject]
    base_from_world: list[float] = msgspec.field(default_factory=lambda: list(DEFAULT_BASE_FROM_WORLD))
    header: Header = msgspec.field(default_factory=Header)


class Command(Message, tag="controller.command.v2"):
    """A remote-operation command on ``bikvil/controller/<robot>/cmd/<operator>``; answered by Ack or ErrorReply.

    ``load``: ``model`` (a TaskModel) or ``task`` (fetched from ``bikvil/task/<task>/model``);
    ``set_scene``: ``scene``; ``reset`` releases a latched emergency stop; the others take no argument.
    Who sends it is the key's last chunk, which the router's access control ties to the sender's certificate
    (v2: the free-text ``operator`` field of v1 is gone).
    """

    op: CommandOp
    model: Optional[TaskModel] = None
    task: str = ""
    scene: Optional[Scene] = None
    header: Header = msgspec.field(default_factory=Header)


class ControllerState(Message, tag="controller.state.v1"):
    """The controller's state, published at ≥ 50 Hz on ``bikvil/controller/<robot>/state``.

    ``tcp``: side → TCP pose (16 numbers) in the robot base frame; ``phase``: side → Bi-KAC phase;
    ``errors``: constraint / reach errors (m, rad for ``:rot``); ``halted_at``: when the watchdog or an
    estop halted the arms (0: not halted); ``last_heartbeat``: the run's operator's last heartbeat; both on the
    service's monotonic clock (compare them with each other only). ``operator``: who started the run.
    """

    robot: str
    state: RunState
    task: str = ""
    plant: str = ""
    t: float = 0.0
    joint_names: list[str] = []
    q: list[float] = []
    dq: list[float] = []
    tcp: dict[str, list[float]] = {}
    hands_closed: dict[str, bool] = {}
    phase: dict[str, str] = {}
    errors: dict[str, float] = {}
    progress: float = 0.0
    message: str = ""
    halted_at: float = 0.0
    last_heartbeat: float = 0.0
    objects: dict[str, list[float]] = {}
    operator: str = ""
    header: Header = msgspec.field(default_factory=Header)


class Heartbeat(Message, tag="controller.heartbeat.v2"):
    """An operator is watching; sent at ~50 Hz on ``bikvil/controller/<robot>/heartbeat/<operator>`` (the
    operator is the key's last chunk, as for commands; v2: no ``operator`` field)."""

    header: Header = msgspec.field(default_factory=Header)


class JointTargets(Message, tag="robot.joint_targets.v1"):
    """Controller → bridge on ``bikvil/robot/<robot>/joint_targets``: position and velocity targets for the
    next cycle (``dt`` s), and hand commands (side → closed)."""

    joint_names: list[str]
    q: list[float]
    dq: list[float]
    dt: float
    hands_closed: dict[str, bool] = {}
    halt: bool = False
    header: Header = msgspec.field(default_factory=Header)


class JointStates(Message, tag="robot.joint_states.v1"):
    """Bridge → controller on ``bikvil/robot/<robot>/joint_states``: measured joints and hand states."""

    joint_names: list[str]
    q: list[float]
    dq: list[float]
    hands_closed: dict[str, bool] = {}
    header: Header = msgspec.field(default_factory=Header)
