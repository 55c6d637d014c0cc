"""FrameBatch messages → arrays, and collecting the batches of a demo until all its frames are in (pure)."""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo, FrameBatch

from .core import Intrinsics
from .detect import HandposeError


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    if not data:
        raise HandposeError(f"{what}: empty image")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise HandposeError(f"{what}: not a decodable PNG/JPEG image")
    return img


def decode_rgb(data: bytes, what: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_COLOR, what)
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth(data: bytes, depth_scale: float, what: str) -> np.ndarray:
    """Metres (float32), NaN where the sensor gave 0."""
    img = _decode(data, cv2.IMREAD_UNCHANGED, what)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise HandposeError(f"{what}: depth must be a 16-bit single-channel PNG, got {img.dtype} {img.shape}")
    d = img.astype(np.float32) * np.float32(depth_scale)
    d[img == 0] = np.nan
    return d


def decode_mask(data: bytes, what: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED, what)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise HandposeError(f"{what}: a mask must be an 8-bit single-channel PNG, got {img.dtype} {img.shape}")
    return img


def intrinsics(c: CameraInfo, where: str) -> Intrinsics:
    if c.width <= 0 or c.height <= 0 or c.fx <= 0 or c.fy <= 0 or c.depth_scale <= 0:
        raise HandposeError(f"{where}: camera needs positive width, height, fx, fy and depth_scale, got {c}")
    return Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy)


def check_batch(fb: FrameBatch) -> None:
    """Counts and indices of a batch make sense; HandposeError naming the field otherwise."""
    where = f"demo {fb.task}/{fb.demo} batch at frame {fb.first}"
    n = len(fb.rgb)
    if n == 0:
        raise HandposeError(f"{where}: rgb: no frames in the batch")
    if len(fb.depth) != n:
        raise HandposeError(f"{where}: depth: {len(fb.depth)} images for {n} rgb images")
    if fb.masks and len(fb.masks) != n:
        raise HandposeError(f"{where}: masks: {len(fb.masks)} images for {n} rgb images")
    if fb.first < 0 or fb.total < 1 or fb.first + n > fb.total:
        raise HandposeError(f"{where}: frames {fb.first}..{fb.first + n - 1} do not fit total={fb.total}")
    if not fb.fps > 0:
        raise HandposeError(f"{where}: fps must be positive, got {fb.fps}")
    intrinsics(fb.camera, where)


@dataclass
class DemoBuffer:
    """Encoded frames of one demo as they arrive (re-sent batches overwrite); complete when all are in."""

    task: str
    demo: str
    total: int
    fps: float
    camera: CameraInfo
    hands: list[str]
    rgb: dict[int, bytes] = field(default_factory=dict)
    depth: dict[int, bytes] = field(default_factory=dict)
    masks: dict[int, bytes] = field(default_factory=dict)

    def add(self, fb: FrameBatch) -> None:
        check_batch(fb)
        if fb.total != self.total or fb.camera != self.camera:
            # the demo was re-sent with other settings: start over
            self.total, self.camera, self.fps = fb.total, fb.camera, fb.fps
            self.rgb.clear(), self.depth.clear(), self.masks.clear()
        for i in range(len(fb.rgb)):
            self.rgb[fb.first + i] = fb.rgb[i]
            self.depth[fb.first + i] = fb.depth[i]
            if fb.masks:
                self.masks[fb.first + i] = fb.masks[i]

    @property
    def complete(self) -> bool:
        return len(self.rgb) == self.total

    def decode(self) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray] | None]:
        """All frames in order: rgb (H, W, 3) uint8, depth metres, masks or None."""
        where = f"demo {self.task}/{self.demo}"
        cam = self.camera
        rgb = [decode_rgb(self.rgb[t], f"{where} frame {t} rgb") for t in range(self.total)]
        depth = [decode_depth(self.depth[t], cam.depth_scale, f"{where} frame {t} depth") for t in range(self.total)]
        masks = None
        if len(self.masks) == self.total:
            masks = [decode_mask(self.masks[t], f"{where} frame {t} mask") for t in range(self.total)]
        return rgb, depth, masks

    @classmethod
    def start(cls, fb: FrameBatch) -> "DemoBuffer":
        b = cls(task=fb.task, demo=fb.demo, total=fb.total, fps=fb.fps, camera=fb.camera, hands=list(fb.hands))
        b.add(fb)
        return b
