"""The Foxglove channels of bikvil: one definition for the MCAP export (``bikvil export-foxglove``) and the live
bridge (``python -m bikvil_ingest.console.foxglove_live``), so a recording and the live view look alike.

Every channel is JSON with a JSON Schema. For a bus message on key ``K`` (:meth:`FoxgloveChannels.convert`):

- ``K``: schema the message's tag (``msgspec.json.schema`` of its Struct), for every known message;
- ``K/rgb``: ``foxglove.CompressedImage`` (frame ``<demo>/camera``), one per RGB image of a FrameBatch;
- ``bikvil/controller/<robot>/state/tf``: ``foxglove.FrameTransforms`` from a ControllerState: every URDF joint
  parent → child, ``world`` → ``object/<name>``;
- ``bikvil/controller/<robot>/state/entities``: ``foxglove.SceneUpdate`` from a ControllerState (and the scene and
  model seen before): objects' keypoints and names, the TCPs, the model's constraints (targets, lines, planes,
  curves in the master's current frame);
- ``bikvil/controller/<robot>/state/robot_description``: ``std_msgs/String``, the URDF (``package://armar/``
  meshes), with the first state of a robot;
- ``bikvil/task/<task>/model/graph``: ``bikvil.ModelGraphView`` (nodes, edges with constraint types,
  coordination) from a TaskModelUpdate.

Frames: the URDF root link ``world`` is the robot base frame (x forward, y left, z up; m); objects' poses and points
are in it (the controller's convention). A master's frame (R, o) is rebuilt from its current keypoints by Kabsch
(Y ≈ R·local_coords + o, :func:`bikvil_shared.geometry.kabsch`), so constraint geometry moves with the master.
"""
from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import msgspec
import numpy as np

from bikvil_proto.controller import ControllerState, Scene
from bikvil_proto.model import TaskModelUpdate
from bikvil_proto.perception import FrameBatch

from . import topics, urdf
from .geometry import kabsch

COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
RAW_SCHEMA = {"title": "bikvil.raw", "type": "object",
              "properties": {"raw_base64": {"type": "string", "contentEncoding": "base64"}}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms", "type": "object",
    "properties": {"transforms": {"type": "array", "items": {"type": "object", "properties": {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VEC, "rotation": _QUAT}}}},
}
SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate", "type": "object",
    "properties": {"deletions": {"type": "array", "items": {"type": "object"}},
                   "entities": {"type": "array", "items": {"type": "object", "properties": {
                       "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                       "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                       "spheres": {"type": "array"}, "lines": {"type": "array"}, "texts": {"type": "array"},
                       "arrows": {"type": "array"}, "cubes": {"type": "array"}}}}},
}
STRING_SCHEMA = {"title": "std_msgs/String", "type": "object", "properties": {"data": {"type": "string"}}}
GRAPH_SCHEMA = {
    "title": "bikvil.ModelGraphView", "type": "object",
    "properties": {"task": {"type": "string"}, "revision": {"type": "integer"},
                   "nodes": {"type": "array", "items": {"type": "object"}},
                   "edges": {"type": "array", "items": {"type": "object"}},
                   "coordination": {"type": "object"}},
}
#: colours (RGBA 0..1) of the scene entities
COLOURS = {"object": (0.18, 0.55, 0.25, 1.0), "tcp": (0.85, 0.2, 0.2, 1.0), "constraint": (0.17, 0.33, 0.78, 1.0),
           "text": (1.0, 1.0, 1.0, 1.0)}
KEYPOINT_SIZE = 0.008   #: diameter (m) of an object keypoint sphere
TARGET_SIZE = 0.02      #: diameter (m) of a constraint target sphere


@dataclass
class Out:
    """One message of a Foxglove channel: ``topic``, schema ``name`` and JSON ``schema``, JSON ``data``."""

    topic: str
    name: str
    schema: dict
    data: bytes
    time_ns: int


def stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def quaternion(R: np.ndarray) -> dict:
    """Unit quaternion {x, y, z, w} of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-12))
        q = np.zeros(3)
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        w = (m[k, j] - m[j, k]) / s
        x, y, z = q
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def pose_json(T: np.ndarray) -> dict:
    return {"position": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3])},
            "orientation": quaternion(T[:3, :3])}


def _point(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _colour(name: str) -> dict:
    return dict(zip("rgba", COLOURS[name]))


@lru_cache(maxsize=4)
def robot_model(name: str = "armar6") -> tuple[urdf.Robot, str]:
    """(kinematic tree, cleaned URDF text) of the controller's robot (the ``armar`` package)."""
    text = urdf.clean_text(urdf.armar_urdf_path(name).read_text())
    return urdf.parse(text), text


def graph_view(up) -> dict:
    """The HMSR graph of a TaskModelUpdate as plain JSON (nodes, edges with constraint types, coordination)."""
    m = up.model
    return {"task": m.task, "revision": up.revision,
            "nodes": [{"name": o.name, "kind": o.kind, "static": o.static, "level": o.level} for o in m.objects],
            "edges": [{"slave": e.slave, "master": e.master, "kind": e.kind,
                       "constraints": [c.type for c in e.constraints]} for e in m.edges],
            "coordination": msgspec.to_builtins(m.coordination)}


class FoxgloveChannels:
    """Turns bus messages into Foxglove channel messages; remembers the last scene per robot and the last model
    per task (for keypoints and constraints) and which robots' descriptions were sent."""

    def __init__(self) -> None:
        self.scenes: dict[str, Any] = {}
        self.models: dict[str, Any] = {}
        self.described: set[str] = set()

    def convert(self, key: str, msg: Any, t_ns: int) -> list[Out]:
        """The channel messages for ``msg`` (a decoded message, or None for an undecodable payload) on ``key``."""
        out = [Out(key, msg.__struct_config__.tag, message_schema(type(msg)), msgspec.json.encode(msg), t_ns)]
        if isinstance(msg, FrameBatch):
            for i, img in enumerate(msg.rgb):
                t = t_ns + i  # keep frames of one batch ordered
                out.append(Out(key + "/rgb", "foxglove.CompressedImage", COMPRESSED_IMAGE_SCHEMA, json.dumps({
                    "timestamp": stamp(t), "frame_id": f"{msg.demo}/camera", "format": msg.rgb_encoding,
                    "data": base64.b64encode(img).decode()}).encode(), t))
        elif isinstance(msg, TaskModelUpdate):
            self.models[msg.model.task] = msg
            out.append(Out(f"{key}/graph", "bikvil.ModelGraphView", GRAPH_SCHEMA,
                           json.dumps(graph_view(msg)).encode(), t_ns))
        elif isinstance(msg, Scene) and topics.CONTROLLER_SCENE.matches(key):
            self.scenes[topics.CONTROLLER_SCENE.parse(key)["robot"]] = msg
        elif isinstance(msg, ControllerState):
            out.extend(self.state_views(msg, t_ns))
        return out

    def description(self, robot: str, t_ns: int) -> Out:
        _, text = robot_model()
        return Out(f"{topics.CONTROLLER_STATE.key(robot=robot)}/robot_description", "std_msgs/String", STRING_SCHEMA,
                   json.dumps({"data": text}).encode(), t_ns)

    def state_views(self, st, t_ns: int) -> list[Out]:
        """Transforms and scene entities of one ControllerState (and the robot description the first time)."""
        out = []
        if st.robot not in self.described:
            self.described.add(st.robot)
            out.append(self.description(st.robot, t_ns))
        robot, _ = robot_model()
        q = urdf.armar_q(st.joint_names, st.q)
        tfs = [{"timestamp": stamp(t_ns), "parent_frame_id": j.parent, "child_frame_id": j.child,
                "translation": _point(T[:3, 3]), "rotation": quaternion(T[:3, :3])}
               for j in robot.joints for T in [robot.joint_transform(j, q.get(j.name, 0.0))]]
        for name, T in self.object_poses(st).items():
            tfs.append({"timestamp": stamp(t_ns), "parent_frame_id": robot.root, "child_frame_id": f"object/{name}",
                        "translation": _point(T[:3, 3]), "rotation": quaternion(T[:3, :3])})
        key = topics.CONTROLLER_STATE.key(robot=st.robot)
        out.append(Out(f"{key}/tf", "foxglove.FrameTransforms", FRAME_TRANSFORMS_SCHEMA,
                       json.dumps({"transforms": tfs}).encode(), t_ns))
        out.append(Out(f"{key}/entities", "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA,
                       json.dumps({"deletions": [], "entities": self.entities(st, robot.root, t_ns)}).encode(), t_ns))
        return out

    def object_poses(self, st) -> dict[str, np.ndarray]:
        """Object → base poses (4×4): the state's, else (before a run) the accepted scene's
        (base_from_world · object → world)."""
        out = {}
        scene = self.scenes.get(st.robot)
        B = _matrix(scene.base_from_world) if scene is not None else None
        for o in scene.objects if scene is not None else []:
            T = _matrix(o.pose)
            if B is not None and T is not None:
                out[o.name] = B @ T
        for name, pose in st.objects.items():
            T = _matrix(pose)
            if T is not None:
                out[name] = T
        return out

    def keypoints(self, st) -> dict[str, np.ndarray]:
        """Current keypoints (P, 3; base frame) of every object of the scene the robot accepted: the scene's
        object-frame points moved by the object's pose (:meth:`object_poses`)."""
        scene = self.scenes.get(st.robot)
        poses = self.object_poses(st)
        out = {}
        for o in scene.objects if scene is not None else []:
            T = poses.get(o.name)
            if T is None or o.points is None:
                continue
            pts = np.asarray(o.points.to_numpy(), float).reshape(-1, 3) * o.scale
            out[o.name] = pts @ T[:3, :3].T + T[:3, 3]
        return out

    def entities(self, st, frame: str, t_ns: int) -> list[dict]:
        ts = stamp(t_ns)
        ents = []
        kps = self.keypoints(st)
        for name, pts in kps.items():
            ents.append({"timestamp": ts, "frame_id": frame, "id": f"object/{name}", "frame_locked": False,
                         "lifetime": {"sec": 0, "nsec": 0},
                         "spheres": [{"pose": {"position": _point(p), "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                                      "size": _point([KEYPOINT_SIZE] * 3), "color": _colour("object")} for p in pts],
                         "texts": [{"pose": {"position": _point(pts.mean(0) + [0, 0, 0.08]),
                                             "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                                    "billboard": True, "font_size": 14, "scale_invariant": True,
                                    "color": _colour("text"), "text": name}]})
        tcps = [_matrix(v) for v in st.tcp.values()]
        ents.append({"timestamp": ts, "frame_id": frame, "id": "tcp", "frame_locked": False,
                     "lifetime": {"sec": 0, "nsec": 0},
                     "spheres": [{"pose": pose_json(T), "size": _point([0.03] * 3), "color": _colour("tcp")}
                                 for T in tcps if T is not None]})
        lines = self.constraint_lines(st.task, kps)
        if lines:
            ents.append({"timestamp": ts, "frame_id": frame, "id": "constraints", "frame_locked": False,
                         "lifetime": {"sec": 0, "nsec": 0}, "lines": lines})
        return ents

    def constraint_lines(self, task: str, kps: dict[str, np.ndarray]) -> list[dict]:
        """Line primitives of every constraint of the task's model whose master's keypoints are known:
        p2p the slave keypoint → target, p2l the line (±0.1 m), p2P a 0.1 m square, p2c the curve, p2S the
        surface samples; all in the master's current frame."""
        up = self.models.get(task)
        if up is None:
            return []
        m = up.model
        lines = []
        for e in m.edges:
            for c in e.constraints:
                if not 0 <= c.frame < len(m.frames):
                    continue
                f = m.frames[c.frame]
                P = kps.get(f.master)
                if P is None or max(f.neighbours, default=-1) >= len(P):
                    continue
                R, o = kabsch(np.asarray(f.local_coords.to_numpy(), float), P[f.neighbours])
                pts = constraint_points(c, R, o)
                slave = kps.get(e.slave)
                if c.type == "p2p" and slave is not None and 0 <= c.keypoint < len(slave):
                    pts = [slave[c.keypoint]] + pts
                if len(pts) >= 2:
                    lines.append({"type": 0, "pose": pose_json(np.eye(4)), "thickness": 0.004,
                                  "scale_invariant": False, "points": [_point(p) for p in pts],
                                  "color": _colour("constraint"), "colors": [], "indices": []})
        return lines


def constraint_points(c, R: np.ndarray, o: np.ndarray) -> list[np.ndarray]:
    """Points (base frame) of a polyline that shows constraint ``c`` in the master frame (R, o)."""
    g = {k: np.asarray(v, float) for k, v in msgspec.structs.asdict(c.geometry).items()}
    to = lambda p: R @ p + o  # noqa: E731
    try:
        if c.type == "p2p":
            return [to(g["target"])]
        if c.type == "p2l":
            d = g["direction"] / (np.linalg.norm(g["direction"]) or 1.0)
            return [to(g["point"] - 0.1 * d), to(g["point"] + 0.1 * d)]
        if c.type == "p2P":
            n = g["normal"] / (np.linalg.norm(g["normal"]) or 1.0)
            u = np.cross(n, [1, 0, 0] if abs(n[0]) < 0.9 else [0, 1, 0])
            u /= np.linalg.norm(u)
            v = np.cross(n, u)
            return [to(g["point"] + 0.05 * (a * u + b * v)) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
        if c.type == "p2c":
            return [to(p) for p in g["curve"].reshape(-1, 3)]
        if c.type == "p2S":
            return [to(p) for p in g["surface"].reshape(-1, 3)]
    except (KeyError, ValueError):
        return []
    return []


def _matrix(pose) -> np.ndarray | None:
    """A 4×4 from 16 row-major numbers; None when malformed or non-finite."""
    try:
        T = np.asarray(pose, float).reshape(4, 4)
    except (ValueError, TypeError):
        return None
    return T if np.isfinite(T).all() else None


@lru_cache(maxsize=None)
def message_schema(cls) -> dict:
    """The JSON Schema of a message Struct (its channel's schema)."""
    return msgspec.json.schema(cls)

