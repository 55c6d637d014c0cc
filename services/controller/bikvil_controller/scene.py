"""Scenes: from a :class:`bikvil_proto.controller.Scene` to the controller's :class:`.world.World`.

Each object's keypoints come either from the message (``points``, object frame, in correspondence with the
learned object) or from a synthetic instance of its category (``bikvil_shared.objects.make_instance`` with
``instance_seed``): the same candidate-point correspondence the learner saw in the demos. Poses are given
in the world (table) frame and moved to the robot base frame with ``base_from_world``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bikvil_proto.controller import Scene, SceneObject

from .world import TrackedObject, World

#: anchors (object frame) tried in order for where a hand takes an object when nothing else says so
GRASP_ANCHORS = ("handle", "grasp", "head_top", "lid_top", "centre")


class SceneError(ValueError):
    """A scene that cannot be built; the message names the object and field."""


@dataclass
class Workspace:
    """What a scene may contain, robot base frame. The box holds everything ARMAR-6's arms can reach with margin:
    shoulders ≈ 1.4 m above the floor, arm ≈ 1 m long, the torso lowers by 0.365 m (URDF of ``armar``)."""

    #: lower corner of the box every keypoint, grasp point and object origin must lie in, m
    lower: tuple[float, float, float] = (-0.5, -1.5, -0.2)
    #: upper corner, m
    upper: tuple[float, float, float] = (1.8, 1.5, 2.5)
    #: largest allowed ``SceneObject.scale``
    max_scale: float = 10.0


def _inside(points: np.ndarray, ws: Workspace, where: str) -> None:
    lo, hi = np.asarray(ws.lower, float), np.asarray(ws.upper, float)
    out = np.flatnonzero(((points < lo) | (points > hi)).any(axis=1))
    if out.size:
        p = points[out[0]]
        raise SceneError(f"{where}: point {int(out[0])} at ({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g}) m (robot base "
                         f"frame) is outside the workspace {list(ws.lower)} … {list(ws.upper)} m")


def matrix(values: list[float], where: str) -> np.ndarray:
    """A 4×4 rigid transform from 16 row-major numbers (rotation re-orthonormalised); SceneError if bad."""
    a = np.asarray(values, dtype=float)
    if a.size != 16 or not np.all(np.isfinite(a)):
        raise SceneError(f"{where} must be 16 finite numbers (4×4 row-major), got {a.size}")
    T = a.reshape(4, 4)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1]) or abs(np.linalg.det(R) - 1) > 1e-3 or \
            not np.allclose(R.T @ R, np.eye(3), atol=1e-3):
        raise SceneError(f"{where} is not a rigid transform (last row 0 0 0 1, rotation orthonormal)")
    U, _, Vt = np.linalg.svd(R)
    T = T.copy()
    T[:3, :3] = U @ Vt
    return T


def instance_for(obj: SceneObject):
    """The synthetic instance of a scene object (needs ``instance_seed``)."""
    from bikvil_shared.objects import make_instance

    try:
        return make_instance(obj.category, np.random.default_rng(obj.instance_seed), obj.name)
    except (KeyError, ValueError) as e:
        raise SceneError(f"object {obj.name!r}: no synthetic category {obj.category!r} ({e})") from None


def _points_and_grasp(obj: SceneObject, where: str, ws: Workspace) -> tuple[np.ndarray, np.ndarray, dict]:
    anchors: dict = {}
    if obj.points is not None:
        try:
            pts = obj.points.to_numpy().astype(float)
        except ValueError as e:
            raise SceneError(f"{where}.points: {e}") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3 or not np.all(np.isfinite(pts)):
            raise SceneError(f"{where}.points must be (P ≥ 3, 3) finite numbers, got {pts.shape}")
    elif obj.instance_seed is not None:
        inst = instance_for(obj)
        pts, anchors = inst.points.astype(float), dict(inst.anchors)
    else:
        raise SceneError(f"{where}: give points or instance_seed (where its keypoints are)")
    if not 0 < obj.scale <= ws.max_scale:
        raise SceneError(f"{where}.scale must be > 0 and ≤ {ws.max_scale}, got {obj.scale}")
    pts = pts * obj.scale
    anchors = {k: np.asarray(v, float) * obj.scale for k, v in anchors.items()}
    if obj.grasp_point is not None:
        g = np.asarray(obj.grasp_point, float)
        if g.shape != (3,) or not np.isfinite(g).all():
            raise SceneError(f"{where}.grasp_point must be 3 finite numbers, got {obj.grasp_point}")
    else:
        g = next((anchors[a] for a in GRASP_ANCHORS if a in anchors), None)
        if g is None:
            top = pts[:, 2].max()
            g = np.r_[pts[:, :2].mean(axis=0), top]
    return pts, g, anchors


def build_world(scene: Scene, workspace: Workspace | None = None) -> World:
    """The controller's world for ``scene`` (robot base frame); SceneError naming what is wrong: poses rigid,
    points, grasp points and scales finite, every keypoint and grasp point inside ``workspace``."""
    ws = workspace or Workspace()
    if not scene.objects:
        raise SceneError("scene.objects is empty")
    base = matrix(scene.base_from_world, "scene.base_from_world")
    objs, seen = [], set()
    for i, o in enumerate(scene.objects):
        where = f"scene.objects[{i}] ({o.name!r})"
        if o.name in seen:
            raise SceneError(f"{where}: duplicate object name")
        seen.add(o.name)
        pts, grasp, anchors = _points_and_grasp(o, where, ws)
        T = base @ matrix(o.pose, f"{where}.pose")
        _inside(T[None, :3, 3], ws, f"{where}.pose (origin)")
        _inside(pts @ T[:3, :3].T + T[:3, 3], ws, f"{where}.points")
        _inside((T[:3, :3] @ grasp + T[:3, 3])[None], ws, f"{where}.grasp_point")
        t = TrackedObject(o.name, o.category, pts, T, grasp)
        t.anchors = anchors
        objs.append(t)
    return World(objs)
