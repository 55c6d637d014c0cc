"""The object instance: a coloured triangle mesh plus corresponding candidate points (object frame)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ObjectInstance:
    """One object instance: a triangle mesh and its candidate points, both in the object frame.

    Object frame: z up, metres, origin at the bottom centre (the object rests on z = 0).
    ``vertices`` (V, 3) m, ``faces`` (F, 3) int, ``colors`` (V, 3) float in [0, 1];
    ``points`` (P, 3) candidate points on the surface; point i corresponds across instances of the category;
    ``canonical`` (P, 3) the same points on the category's canonical instance;
    ``parts`` named index sets into ``points`` (e.g. "spout", "head", "rim", "centre");
    ``anchors`` named 3-D points of this instance in the object frame (e.g. "spout_tip", "grasp_right").
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    points: np.ndarray
    canonical: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)  # named keypoint index sets, e.g. "spout"
    anchors: dict[str, np.ndarray] = field(default_factory=dict)  # named object-frame points, e.g. "spout_tip"
    params: dict[str, float] = field(default_factory=dict)        # the shape parameters drawn for this instance

    @property
    def extent(self) -> np.ndarray:
        """Axis-aligned size (3,) of the mesh in the object frame, metres."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)
