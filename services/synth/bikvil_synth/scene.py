"""What a scripted demo is, before rendering: the interface between task scripts and the renderer.

World frame: z up, metres, table top at z = 0. Poses are 4×4 homogeneous object→world transforms.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ObjectInstance:
    """One object instance: a triangle mesh and its candidate points, both in the object frame.

    ``vertices`` (V, 3) m, ``faces`` (F, 3) int, ``colors`` (V, 3) float in [0, 1];
    ``points`` (P, 3) candidate points on the surface; point i corresponds across instances of the category;
    ``canonical`` (P, 3) the same points on the category's canonical instance.
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    points: np.ndarray
    canonical: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)  # named keypoint index sets, e.g. "spout"


@dataclass
class Camera:
    """Pinhole camera: intrinsics K (3×3), ``world_to_cam`` (4×4, OpenCV axes: x right, y down, z forward)."""

    width: int
    height: int
    K: np.ndarray
    world_to_cam: np.ndarray


@dataclass
class SynthDemo:
    """A scripted demo: T frames at ``fps``; per object its pose over time; per hand its 21 joints (world)."""

    task: str
    style: str
    demo: str
    fps: float
    objects: list[ObjectInstance]
    poses: dict[str, np.ndarray]            # object name -> (T, 4, 4) object→world
    hands: dict[str, np.ndarray]            # left_hand/right_hand -> (T, 21, 3) world, MANO order
    camera: Camera
    segment: tuple[int, int] = (0, -1)      # frames of the task segment (inclusive start, exclusive end; -1 = end)
    grasps: dict[str, list[tuple[int, int, str]]] = field(default_factory=dict)  # hand -> [(t0, t1, object)]
    truth: dict = field(default_factory=dict)  # style-specific ground truth for tests (e.g. expected graph)

    @property
    def T(self) -> int:
        return next(iter(self.poses.values())).shape[0]
