"""The task model: HMSR graph, geometric constraints with VMPs, grasps and coordination.

Geometry parameters are expressed in the local frame of the constraint (see :class:`LocalFrame`), metres.
"""
from __future__ import annotations

from typing import Literal, Optional

import msgspec

from .common import Header, Message, NDArray

ConstraintType = Literal["p2p", "p2l", "p2P", "p2c", "p2S", "pose"]
NodeKind = Literal["object", "virtual", "hand"]
EdgeKind = Literal["constraint", "grasp"]
Strategy = Literal["uncoordinated_unimanual", "uncoordinated_bimanual", "loosely_coupled", "tightly_coupled_symmetric"]


class ObjectNode(msgspec.Struct, kw_only=True):
    """A node of the HMSR graph. ``level`` 0 = top-level master; larger = further down."""

    name: str
    kind: NodeKind
    category: str = ""
    static: bool = False
    level: int = 0
    source: str = ""   # virtual nodes: the object whose t = 0 point cloud this is (same point indices)


class LocalFrame(msgspec.Struct, kw_only=True):
    """A local frame on a master, rebuilt anywhere from the master's points by Kabsch.

    ``neighbours``: indices of the master's candidate points defining the frame;
    ``local_coords``: (k, 3) their canonical positions in this frame (frame origin at 0).
    Observed neighbours Y ≈ R·local_coords + o gives the frame's rotation R and origin o.
    """

    master: str
    index: int
    neighbours: list[int]
    local_coords: NDArray


class VMP(msgspec.Struct, kw_only=True):
    """Via-point movement primitive y(s) = h(s) + Σ_k ψ_k(s) w_k / Σ_k ψ_k(s), s: 1 → 0.

    h(s) = g + (y0 − g)·s; ψ_k(s) = exp(−(s − c_k)² / (2 width²)).
    ``weights``: (K, D); ``start``/``goal``: (D,); ``duration`` seconds of the demos' mean.
    """

    centres: list[float]
    width: float
    weights: NDArray
    start: list[float]
    goal: list[float]
    duration: float = 1.0
    via_points: list[list[float]] = []  # [s, y_1..y_D]


class Constraint(msgspec.Struct, kw_only=True):
    """A geometric constraint on slave keypoint ``keypoint`` in master frame ``frame`` (index into TaskModel.frames).

    ``geometry`` by type (all in the local frame):
    p2p {target: [3]}; p2l {point: [3], direction: [3]}; p2P {point: [3], normal: [3]};
    p2c {curve: [[3]...]} (polyline samples); p2S {surface: [[3]...], grid: [nu, nv]};
    pose {position: [3], rotation: [9] row-major}: the end pose of the slave's frame (same neighbours as
    ``frame``, applied to the slave's points) in ``frame`` on the virtual master; its VMP is 6-D
    [position, rotation vector of rotation⁻¹·R(t)].
    ``vmp``: the keypoint's local position over time (3-D), fitted over the demos.
    ``spread``: normalised PCA spread σ; ``priority``: 0 highest.
    """

    type: ConstraintType
    priority: int
    keypoint: int
    frame: int
    geometry: dict[str, list] = {}
    spread: list[float] = []
    vmp: Optional[VMP] = None


class GraspInfo(msgspec.Struct, kw_only=True):
    """How a hand holds its object: ``hand_points`` (21, 3) the hand joints in local frame ``frame`` (index into
    TaskModel.frames; median over demos at the middle of the grasp); ``fraction`` the median share of the
    object's travel steps with a firm grasp; ``symmetric_with`` the other hand of a symmetric grasp."""

    frame: int
    hand_points: NDArray
    fraction: float = 1.0
    symmetric_with: Optional[str] = None


class Edge(msgspec.Struct, kw_only=True):
    """slave → master: the slave's motion is defined in a local frame on the master.

    ``grasp`` (grasp edges only): the hand's grasp in a frame of the grasped object.
    """

    master: str
    slave: str
    kind: EdgeKind
    constraints: list[Constraint] = []
    grasp: Optional[GraspInfo] = None


class Coordination(msgspec.Struct, kw_only=True):
    strategy: Strategy
    dominant: Optional[str] = None
    non_dominant: Optional[str] = None
    symmetric_pairs: list[list[str]] = []


class TaskModel(Message, tag="task.model.v1"):
    """The learned model of one task."""

    task: str
    n_demos: int
    objects: list[ObjectNode]
    edges: list[Edge]
    coordination: Coordination
    frames: list[LocalFrame] = []
    canonical: dict[str, NDArray] = {}
    demos: list[str] = []
    settings: dict[str, float] = {}
    scales: dict[str, float] = {}   # spatial scale s per object and hand (m): diameter; hands 3 × diameter
    header: Header = msgspec.field(default_factory=Header)


class ModelDiff(msgspec.Struct, kw_only=True):
    """What changed since the previous model: edges ``slave->master`` and constraints ``slave->master:type#kp``."""

    edges_appeared: list[str] = []
    edges_vanished: list[str] = []
    constraints_appeared: list[str] = []
    constraints_vanished: list[str] = []


class TaskModelUpdate(Message, tag="task.model_update.v1"):
    """Published on ``bikvil/task/<task>/model``: the latest model, its revision and the diff to the previous one."""

    model: TaskModel
    revision: int
    diff: ModelDiff = msgspec.field(default_factory=ModelDiff)
    header: Header = msgspec.field(default_factory=Header)
