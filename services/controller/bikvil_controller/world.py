"""The controller's estimate of the objects: rigid point sets that rest where the scene put them until a
hand grasps them, then move rigidly with the TCP (grasp transform fixed at grasp time).

All poses are 4×4 object → robot-base transforms; points (P, 3) are the object's candidate points in its
own frame, in correspondence with the points the task model was learned from.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TrackedObject:
    """One object: ``points`` (P, 3) object frame, ``pose`` 4×4 object → base, grasp state."""

    name: str
    category: str
    points: np.ndarray
    pose: np.ndarray
    grasp_point: np.ndarray              # (3,) where a hand takes the object, object frame
    held_by: str | None = None
    tcp_to_object: np.ndarray | None = None
    anchors: dict = field(default_factory=dict)   # named object-frame points (synthetic instances)
    followers: dict = field(default_factory=dict)  # side → TCP→object of a second hand on the same object

    def world_points(self) -> np.ndarray:
        return self.points @ self.pose[:3, :3].T + self.pose[:3, 3]


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


class World:
    """Objects by name; the initial point sets are kept for the task model's virtual objects."""

    def __init__(self, objects: list[TrackedObject]):
        self.objects = {o.name: o for o in objects}
        self.initial = {o.name: o.world_points() for o in objects}
        self.initial_pose = {o.name: o.pose.copy() for o in objects}

    def grasp(self, name: str, side: str, tcp_pose: np.ndarray, primary: bool = True) -> None:
        """``side`` takes the object; with two hands on it, the ``primary`` one moves it, the other follows."""
        o = self.objects[name]
        G = inverse(tcp_pose) @ o.pose
        if o.held_by is None:
            o.held_by, o.tcp_to_object = side, G
        elif primary:
            o.followers[o.held_by] = o.tcp_to_object
            o.held_by, o.tcp_to_object = side, G
        else:
            o.followers[side] = G

    def release(self, name: str) -> None:
        o = self.objects[name]
        o.held_by = None
        o.tcp_to_object = None
        o.followers.clear()

    def follow(self, tcp_poses: dict[str, np.ndarray]) -> None:
        """Move every held object rigidly with its hand's TCP."""
        for o in self.objects.values():
            if o.held_by is not None:
                o.pose = tcp_poses[o.held_by] @ o.tcp_to_object

    def points(self, name: str) -> np.ndarray:
        return self.objects[name].world_points()

    def set_pose(self, name: str, pose: np.ndarray) -> None:
        """Overwrite an object's pose (e.g. from a simulator's ground truth after release)."""
        self.objects[name].pose = np.asarray(pose, dtype=float)
