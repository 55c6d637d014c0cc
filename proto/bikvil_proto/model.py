"""The task model: HMSR graph, geometric constraints with VMPs, grasps and coordination.

Geometry parameters are expressed in the local frame of the constraint (see :class:`LocalFrame`), metres.
"""
from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Optional, Union

import msgspec

from .common import Count, Finite, Header, Message, Name, NDArray, Positive, Vec3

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
    index: Count
    neighbours: Annotated[list[Count], msgspec.Meta(min_length=3)]
    local_coords: NDArray


class VMP(msgspec.Struct, kw_only=True):
    """Via-point movement primitive over the phase s (1 = start → 0 = goal), D-dimensional:

        y(s) = h(s) + f(s),   f(s) = Σ_k ψ_k(s) w_k / Σ_k ψ_k(s),   ψ_k(s) = exp(−(s − c_k)² / (2 width²)),

    h(s): the piecewise-linear interpolation, over s, of the anchors (s_j, y_j − f(s_j)) — the goal
    (0, ``goal``), every via point (s*, y*) and the start (1, ``start``) — so y passes exactly through each
    anchor and keeps the learned shape f in between. Without via points h(s) = g + (y0 − g)·s − [f(0)(1 − s) + f(1)s].
    ``centres`` c_k and ``weights`` w (K, D) are learned; ``duration``: seconds from start to goal.
    Evaluated by ``bikvil_shared.vmp`` (learner and controller alike).
    """

    centres: Annotated[list[Finite], msgspec.Meta(min_length=1, max_length=1000)]
    width: Positive
    weights: NDArray
    start: Annotated[list[Finite], msgspec.Meta(min_length=1, max_length=12)]
    goal: Annotated[list[Finite], msgspec.Meta(min_length=1, max_length=12)]
    duration: Positive = 1.0
    via_points: list[Annotated[list[Finite], msgspec.Meta(min_length=2, max_length=13)]] = []  # [s, y_1..y_D]

    def __post_init__(self) -> None:
        D, K = len(self.goal), len(self.centres)
        if len(self.start) != D:
            raise ValueError(f"start has {len(self.start)} values, goal {D}")
        if self.weights.shape != [K, D] or self.weights.dtype not in ("<f4", "<f8"):
            raise ValueError(f"weights must be float ({K}, {D}) for {K} centres and {D}-D goal, "
                             f"got {self.weights.dtype} {self.weights.shape}")
        for i, v in enumerate(self.via_points):
            if len(v) != D + 1 or not 0.0 < v[0] < 1.0:
                raise ValueError(f"via_points[{i}] must be [s, y_1..y_{D}] with 0 < s < 1, got {v}")


class P2PGeometry(msgspec.Struct, kw_only=True, tag="p2p", tag_field="type"):
    """Point to point: the keypoint goes to ``target``."""

    target: Vec3


class P2LGeometry(msgspec.Struct, kw_only=True, tag="p2l", tag_field="type"):
    """Point to line: the keypoint stays on the line through ``point`` along ``direction`` (non-zero)."""

    point: Vec3
    direction: Vec3

    def __post_init__(self) -> None:
        _nonzero(self.direction, "direction")


class P2PlaneGeometry(msgspec.Struct, kw_only=True, tag="p2P", tag_field="type"):
    """Point to plane: the keypoint stays on the plane through ``point`` with ``normal`` (non-zero)."""

    point: Vec3
    normal: Vec3

    def __post_init__(self) -> None:
        _nonzero(self.normal, "normal")


class P2CGeometry(msgspec.Struct, kw_only=True, tag="p2c", tag_field="type"):
    """Point to curve: the keypoint stays on the polyline ``curve`` (M ≥ 2 samples)."""

    curve: Annotated[list[Vec3], msgspec.Meta(min_length=2, max_length=10000)]


class P2SGeometry(msgspec.Struct, kw_only=True, tag="p2S", tag_field="type"):
    """Point to surface: the keypoint stays on the surface sampled at ``grid`` = [nu, nv] points (row-major in
    ``surface``, nu·nv of them, triangulated along the grid)."""

    surface: Annotated[list[Vec3], msgspec.Meta(min_length=4, max_length=100000)]
    grid: Annotated[list[Annotated[int, msgspec.Meta(ge=2, le=10000)]], msgspec.Meta(min_length=2, max_length=2)]

    def __post_init__(self) -> None:
        if self.grid[0] * self.grid[1] != len(self.surface):
            raise ValueError(f"grid {self.grid} needs {self.grid[0] * self.grid[1]} surface points, "
                             f"got {len(self.surface)}")


class PoseGeometry(msgspec.Struct, kw_only=True, tag="pose", tag_field="type"):
    """The end pose of the slave's frame in the master's frame: ``position`` and ``rotation`` (3×3 row-major,
    a proper rotation within 1e-3)."""

    position: Vec3
    rotation: Annotated[list[Finite], msgspec.Meta(min_length=9, max_length=9)]

    def __post_init__(self) -> None:
        R = [self.rotation[0:3], self.rotation[3:6], self.rotation[6:9]]
        for i in range(3):
            for j in range(3):
                dot = sum(R[i][k] * R[j][k] for k in range(3))
                if abs(dot - (1.0 if i == j else 0.0)) > 1e-3:
                    raise ValueError(f"rotation is not orthonormal (row {i} · row {j} = {dot:.4g})")
        det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
               + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
        if det < 0:
            raise ValueError("rotation is a reflection (determinant < 0)")


def _nonzero(v: list[float], what: str) -> None:
    if math.sqrt(sum(x * x for x in v)) < 1e-9:
        raise ValueError(f"{what} has zero length")


Geometry = Union[P2PGeometry, P2LGeometry, P2PlaneGeometry, P2CGeometry, P2SGeometry, PoseGeometry]
GEOMETRY: dict[str, type] = {g.__struct_config__.tag: g for g in Geometry.__args__}


def make_geometry(ctype: str, fields: dict[str, Any]) -> Geometry:
    """The typed geometry of a constraint of type ``ctype`` from plain fields (ValueError when they do not fit)."""
    if ctype not in GEOMETRY:
        raise ValueError(f"unknown constraint type {ctype!r} (known: {', '.join(GEOMETRY)})")
    try:
        return msgspec.convert(dict(fields), GEOMETRY[ctype])
    except msgspec.ValidationError as e:
        raise ValueError(f"{ctype} geometry: {e}") from None


class Constraint(msgspec.Struct, kw_only=True):
    """A geometric constraint on slave keypoint ``keypoint`` in master frame ``frame`` (index into TaskModel.frames).

    ``geometry``: one tagged Struct per type (its ``type`` field: p2p, p2l, p2P, p2c, p2S, pose), all in the local
    frame, metres. A pose constraint's geometry is the end pose of the slave's frame (same neighbours as
    ``frame``, applied to the slave's points) in ``frame`` on the virtual master; its VMP is 6-D
    [position, rotation vector of rotation⁻¹·R(t)].
    ``vmp``: the keypoint's local position over time (3-D), fitted over the demos.
    ``spread``: normalised PCA spread σ; ``priority``: 0 highest.
    """

    priority: Annotated[int, msgspec.Meta(ge=0, le=100)]
    keypoint: Count
    frame: Count
    geometry: Geometry
    spread: Annotated[list[Finite], msgspec.Meta(max_length=6)] = []
    vmp: Optional[VMP] = None

    @property
    def type(self) -> ConstraintType:
        """The constraint type: the tag of ``geometry``."""
        return self.geometry.__struct_config__.tag


class GraspInfo(msgspec.Struct, kw_only=True):
    """How a hand holds its object: ``hand_points`` (21, 3) the hand joints in local frame ``frame`` (index into
    TaskModel.frames; median over demos at the middle of the grasp); ``fraction`` the median share of the
    object's travel steps with a firm grasp; ``symmetric_with`` the other hand of a symmetric grasp."""

    frame: Count
    hand_points: NDArray
    fraction: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 1.0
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


class TaskModel(Message, tag="task.model.v2"):
    """The learned model of one task."""

    task: Name
    n_demos: Annotated[int, msgspec.Meta(ge=1, le=100000)]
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


class TaskModelUpdate(Message, tag="task.model_update.v2"):
    """Published on ``bikvil/task/<task>/model``: the latest model, its revision and the diff to the previous one."""

    model: TaskModel
    revision: int
    diff: ModelDiff = msgspec.field(default_factory=ModelDiff)
    header: Header = msgspec.field(default_factory=Header)


class ModelGraph(Message, tag="task.model_graph.v1"):
    """The HMSR graph picture of a task model, answered on ``bikvil/task/<task>/graph`` (SVG, UTF-8 bytes)."""

    task: str
    revision: int
    svg: bytes
    header: Header = msgspec.field(default_factory=Header)
