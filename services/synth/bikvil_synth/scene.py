"""What a scripted demo is, before rendering: the interface between task scripts and the renderer.

World frame: z up, metres, table top at z = 0. Poses are 4×4 homogeneous object→world transforms.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the object instance lives in bikvil_shared.objects (the controller builds scenes from it too);
# re-exported here so the renderer and the task scripts read one interface
from bikvil_shared.objects import ObjectInstance  # noqa: F401  (same fields as before, plus anchors/params)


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
