"""From a TaskModel and the scene's objects to what each hand has to do.

- grasp edges (one end a hand node, the other an object) say which hand takes which object;
- constraint edges ``slave → master`` on an object held by a hand become that hand's keypoint tasks; the
  master is a scene object (static, or moving in the other hand) or a virtual object (the initial state
  of a moving object, i.e. that object's points at the start of the reproduction);
- a ``pose`` constraint of a held object to its own virtual object makes it a free master that follows a
  task-space VMP.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from bikvil_proto.model import Constraint, LocalFrame, TaskModel

from .constraints import ConstraintError, LocalConstraint

_VIRTUAL_AFFIXES = re.compile(r"^(virtual[_\-.:@]?|v[_\-.:@])|([_\-.:@]?virtual|[_\-.:@](v|v0|0|init|initial|start))$")


class PlanError(ValueError):
    """The task model does not fit the scene (missing object, bad index, ...); says which and where."""


def hand_side(name: str) -> str | None:
    """``left`` / ``right`` from a hand node's name (left_hand, lh, hand_left, ...), else None."""
    n = name.lower()
    if "left" in n or n in ("lh", "l"):
        return "left"
    if "right" in n or n in ("rh", "r"):
        return "right"
    return None


def virtual_target(name: str, objects: set[str], category_of: dict[str, str], category: str,
                   source: str = "") -> str | None:
    """The scene object a virtual node stands for: its ``source``, else its name without a virtual affix,
    else the only object of the same category."""
    if source in objects:
        return source
    if name in objects:
        return name
    stripped = _VIRTUAL_AFFIXES.sub("", name)
    if stripped in objects:
        return stripped
    same = [o for o in objects if category and category_of.get(o) == category]
    return same[0] if len(same) == 1 else None


@dataclass
class KeypointTask:
    """One constraint of a held object: keypoint index on the slave, master and its local frame."""

    name: str
    constraint: LocalConstraint
    msg: Constraint
    frame: LocalFrame
    frame_coords: np.ndarray
    master: str                 # scene object whose points define the frame
    master_virtual: bool        # True: the frame is on the master's initial points
    keypoint: int
    priority: int


@dataclass
class HandPlan:
    """What one hand does: the object it grasps, where (a point in a local frame of that object, or None:
    the scene's grasp point), and the keypoint tasks of that object."""

    side: str
    obj: str | None = None
    tasks: list[KeypointTask] = field(default_factory=list)
    grasp_frame: LocalFrame | None = None
    grasp_coords: np.ndarray | None = None
    grasp_local: np.ndarray | None = None
    primary: bool = True        # False: the second hand on an object another hand moves (symmetric grasp)


def _check_vmp(c: Constraint) -> None:
    """A VMP fits its constraint: (K, D) weights for K centres, D = 3 (keypoint) or 3/6 (pose)."""
    v = c.vmp
    if v is None:
        return
    dims = (3, 6) if c.type == "pose" else (3,)
    w = v.weights.to_numpy()
    if w.ndim != 2 or w.shape[0] != len(v.centres) or w.shape[1] not in dims:
        raise ValueError(f"vmp.weights shape {list(w.shape)} must be ({len(v.centres)}, {' or '.join(map(str, dims))})")
    if len(v.start) != w.shape[1] or len(v.goal) != w.shape[1]:
        raise ValueError(f"vmp.start/goal must have {w.shape[1]} numbers, got {len(v.start)}/{len(v.goal)}")
    if not v.width > 0 or not v.duration > 0:
        raise ValueError(f"vmp.width and vmp.duration must be > 0, got {v.width} and {v.duration}")


def compile_plan(model: TaskModel, objects: dict[str, int], categories: dict[str, str],
                 grasp_keypoints: tuple[int, ...] = (9,)) -> dict[str, HandPlan]:
    """Hand plans for ``model`` in a scene with ``objects`` (name → number of points) and their categories.

    ``grasp_keypoints``: hand joints (MANO order) whose mean, from a grasp edge's ``hand_points``, is where
    the TCP takes the object."""
    nodes = {n.name: n for n in model.objects}
    names = set(objects)
    plans = {s: HandPlan(s) for s in ("left", "right")}
    held: dict[str, str] = {}

    def scene_object(node_name: str, where: str) -> tuple[str, bool]:
        node = nodes.get(node_name)
        kind = node.kind if node else "object"
        if kind == "virtual":
            real = virtual_target(node_name, names, categories, node.category if node else "",
                                  node.source if node else "")
            if real is None:
                raise PlanError(f"{where}: virtual object {node_name!r} matches no scene object "
                                f"(scene has {sorted(names)})")
            return real, True
        if node_name not in names:
            raise PlanError(f"{where}: object {node_name!r} is not in the scene (scene has {sorted(names)})")
        return node_name, False

    for i, e in enumerate(model.edges):
        if e.kind != "grasp":
            continue
        ends = [(e.slave, nodes.get(e.slave)), (e.master, nodes.get(e.master))]
        hand = [n for n, nd in ends if (nd is not None and nd.kind == "hand") or hand_side(n) and n not in names]
        other = [n for n, _ in ends if n not in hand]
        if len(hand) != 1 or len(other) != 1:
            raise PlanError(f"edges[{i}]: a grasp edge needs one hand and one object, got {e.slave!r} → {e.master!r}")
        side = hand_side(hand[0])
        if side is None:
            raise PlanError(f"edges[{i}]: cannot tell the side of hand {hand[0]!r} (name it left_hand / right_hand)")
        obj, _ = scene_object(other[0], f"edges[{i}]")
        if plans[side].obj not in (None, obj):
            raise PlanError(f"edges[{i}]: {side} hand grasps both {plans[side].obj!r} and {obj!r}")
        plans[side].obj = obj
        held[obj] = side
        if e.grasp is not None:
            g = e.grasp
            if not 0 <= g.frame < len(model.frames):
                raise PlanError(f"edges[{i}].grasp: frame {g.frame} but the model has {len(model.frames)} frames")
            try:
                hp = g.hand_points.to_numpy().astype(float)
                coords = model.frames[g.frame].local_coords.to_numpy().astype(float)
            except ValueError as err:
                raise PlanError(f"edges[{i}].grasp: {err}") from None
            if hp.ndim != 2 or hp.shape[1] != 3 or max(grasp_keypoints) >= len(hp):
                raise PlanError(f"edges[{i}].grasp.hand_points must be (21, 3), got {hp.shape}")
            plans[side].grasp_frame = model.frames[g.frame]
            plans[side].grasp_coords = coords
            plans[side].grasp_local = hp[list(grasp_keypoints)].mean(axis=0)
    for side, p in plans.items():
        p.primary = p.obj is None or held[p.obj] == side
    for i, e in enumerate(model.edges):
        if e.kind != "constraint":
            continue
        slave, _ = scene_object(e.slave, f"edges[{i}].slave")
        side = held.get(slave)
        if side is None:
            continue  # a slave no hand moves (nothing to control)
        for j, c in enumerate(e.constraints):
            where = f"edges[{i}].constraints[{j}] ({e.slave}→{e.master} {c.type})"
            if not 0 <= c.frame < len(model.frames):
                raise PlanError(f"{where}: frame {c.frame} but the model has {len(model.frames)} frames")
            fr = model.frames[c.frame]
            master, virtual = scene_object(fr.master, f"{where} frame {c.frame}")
            if c.type != "pose" and not 0 <= c.keypoint < objects[slave]:
                raise PlanError(f"{where}: keypoint {c.keypoint} but {slave!r} has {objects[slave]} points")
            try:
                lc = LocalConstraint(c)
                coords = fr.local_coords.to_numpy().astype(float)
                _check_vmp(c)
            except (ConstraintError, ValueError) as err:
                raise PlanError(f"{where}: {err}") from None
            if coords.shape != (len(fr.neighbours), 3):
                raise PlanError(f"{where}: frame {c.frame} local_coords {coords.shape} do not match its "
                                f"{len(fr.neighbours)} neighbours")
            if len(fr.neighbours) < 3 or max(fr.neighbours) >= objects[master] or min(fr.neighbours) < 0:
                raise PlanError(f"{where}: frame {c.frame} needs ≥ 3 neighbour indices < {objects[master]}")
            plans[side].tasks.append(KeypointTask(
                name=f"{e.slave}->{e.master}:{c.type}#{c.keypoint}", constraint=lc, msg=c, frame=fr,
                frame_coords=coords, master=master, master_virtual=virtual, keypoint=c.keypoint,
                priority=c.priority))
    return plans
