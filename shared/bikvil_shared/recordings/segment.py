"""The task segment of a long recording: from the first to the last frame in which the demonstrator moves.

No hand detector runs while importing (that is perception's job, later), so "a moving hand" is measured as what
a demonstration shows when a hand moves: depth that changes between consecutive frames. Each frame's depth is
reduced to ``width`` pixels across (nearest neighbour); a pixel moves when it is known in both frames and its
depth changes by more than ``depth_change_m``; a frame moves when more than ``min_fraction`` of its pixels move.
The segment is [first moving frame − margin, last moving frame + margin + 1), clipped to the recording.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SegmentSettings:
    """Motion segmentation (defaults: a hand at 0.5–1.5 m moves well over 1 cm per frame at 15–30 fps; the
    Azure Kinect's and D400's depth noise at 1 m is a few millimetres).
    Variables ``BIKVIL_RECORDING_SEGMENT_<FIELD>``."""

    width: int = 80                 #: depth reduced to this many pixels across before differencing
    depth_change_m: float = 0.015   #: a pixel moves when its depth changes more than this between frames (m)
    min_fraction: float = 0.002     #: a frame moves when more than this fraction of its pixels move
    margin_s: float = 0.5           #: kept before the first and after the last moving frame (s)

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> "SegmentSettings":
        from ..settings import load
        return load(cls, "recording_segment", env)


class MotionSegmenter:
    """Feed depth images in time order with :meth:`add`; :meth:`segment` gives [start, end) frame numbers."""

    def __init__(self, s: SegmentSettings | None = None):
        self.s = s or SegmentSettings()
        self.prev: np.ndarray | None = None
        self.moving: list[bool] = []

    def add(self, depth_m: np.ndarray) -> None:
        import cv2
        h, w = depth_m.shape
        sw = max(1, min(self.s.width, w))
        small = cv2.resize(np.nan_to_num(depth_m.astype(np.float32)), (sw, max(1, round(h * sw / w))),
                           interpolation=cv2.INTER_NEAREST)
        if self.prev is None:
            self.moving.append(False)
        else:
            known = (small > 0) & (self.prev > 0)
            frac = float((known & (np.abs(small - self.prev) > self.s.depth_change_m)).sum()) / small.size
            self.moving.append(frac > self.s.min_fraction)
        self.prev = small

    def segment(self, fps: float) -> tuple[int, int] | None:
        """[start, end) around the moving frames with the margin, or None when nothing moves."""
        idx = np.nonzero(self.moving)[0]
        if not len(idx):
            return None
        m = int(round(self.s.margin_s * fps))
        # frame i moving means it differs from frame i-1: the motion starts at i-1
        return max(0, int(idx[0]) - 1 - m), min(len(self.moving), int(idx[-1]) + 1 + m)
