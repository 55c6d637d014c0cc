"""A demo's frames as arrays for tracking: checking, and FrameBatch messages to and from arrays.

Batches are collected by the shared assembler (``bikvil_shared.frames``: any order, a demo re-sent with another
camera starts over); :func:`demo_frames` turns a complete demo into :class:`DemoFrames`.

Images travel as PNG/JPEG bytes (RGB images, decoded to RGB order), depth as 16-bit PNG in depth units
(``camera.depth_scale`` metres per unit, 0 = missing), masks as 8-bit PNG object ids (0 = background,
i = ``objects[i-1]``).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_shared.frames import DemoFrameBuffer, FrameError, decode_depth, decode_mask, decode_rgb  # noqa: F401


@dataclass
class DemoFrames:
    """All frames of one demo: ``rgb`` (T,H,W,3) uint8, ``depth`` (T,H,W) float32 metres (0 = missing),
    ``masks`` (T,H,W) uint8 object ids or None."""

    task: str
    demo: str
    fps: float
    camera: CameraInfo
    objects: list[str]
    categories: dict[str, str]
    rgb: np.ndarray
    depth: np.ndarray
    masks: np.ndarray | None = None

    @property
    def T(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def K(self) -> np.ndarray:
        c = self.camera
        return np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1]], dtype=np.float64)


def check_frames(f: DemoFrames) -> None:
    """Shapes agree with the camera, depth is not empty, masks name known objects; FrameError otherwise."""
    where = f"demo {f.task}/{f.demo}"
    c = f.camera
    if c.width <= 0 or c.height <= 0 or c.fx <= 0 or c.fy <= 0:
        raise FrameError(f"{where}: camera must have positive width, height, fx, fy (got {c})")
    if f.rgb.ndim != 4 or f.rgb.shape[-1] != 3:
        raise FrameError(f"{where}: rgb must be (T,H,W,3), got {f.rgb.shape}")
    T, H, W = f.rgb.shape[:3]
    if T < 1:
        raise FrameError(f"{where}: no frames")
    if (H, W) != (c.height, c.width):
        raise FrameError(f"{where}: rgb is {W}x{H} but camera says {c.width}x{c.height}")
    if f.depth.shape != (T, H, W):
        raise FrameError(f"{where}: depth is {f.depth.shape}, rgb is {(T, H, W)}")
    if f.masks is not None and f.masks.shape != (T, H, W):
        raise FrameError(f"{where}: masks are {f.masks.shape}, rgb is {(T, H, W)}")
    if not f.objects:
        raise FrameError(f"{where}: the object list is empty")
    for t in range(T):
        if not np.any(f.depth[t] > 0):
            raise FrameError(f"{where} frame {t}: depth is empty (no pixel > 0)")
    if f.masks is not None and int(f.masks.max()) > len(f.objects):
        raise FrameError(f"{where}: mask id {int(f.masks.max())} but only {len(f.objects)} objects")


def decode_batch(b: FrameBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """rgb (n,H,W,3) uint8, depth (n,H,W) float32 m (0 = missing), masks (n,H,W) uint8 or None; FrameError on bad
    frames (the images decoded by ``bikvil_shared.frames``)."""
    where = f"demo {b.task}/{b.demo}"
    n = len(b.rgb)
    if len(b.depth) != n:
        raise FrameError(f"{where} batch at {b.first}: {n} rgb images but {len(b.depth)} depth images")
    if b.masks and len(b.masks) != n:
        raise FrameError(f"{where} batch at {b.first}: {n} rgb images but {len(b.masks)} masks")
    if b.first < 0 or b.total < 1 or b.first + n > b.total:
        raise FrameError(f"{where}: batch frames {b.first}..{b.first + n - 1} outside 0..{b.total - 1}")
    size = (b.camera.width, b.camera.height)
    fr = [f"{where} frame {b.first + i}" for i in range(n)]
    rgb = np.stack([decode_rgb(b.rgb[i], f"{fr[i]}: rgb", size) for i in range(n)])
    depth = np.stack([decode_depth(b.depth[i], b.camera.depth_scale, f"{fr[i]}: depth", size) for i in range(n)])
    masks = np.stack([decode_mask(b.masks[i], f"{fr[i]}: mask", size) for i in range(n)]) if b.masks else None
    return rgb, np.nan_to_num(depth, nan=0.0), masks


def demo_frames(buf: DemoFrameBuffer) -> DemoFrames:
    """A complete demo from the shared assembler as tracking's DemoFrames (depth 0 where missing), checked."""
    img = buf.decode()
    h = buf.head
    f = DemoFrames(task=h.task, demo=h.demo, fps=h.fps, camera=h.camera, objects=list(h.objects),
                   categories=dict(h.categories), rgb=img.rgb, depth=np.nan_to_num(img.depth, nan=0.0),
                   masks=img.masks)
    check_frames(f)
    return f


def encode_frames(f: DemoFrames, first: int = 0, n: int | None = None, **extra) -> FrameBatch:
    """FrameBatch of frames first..first+n-1 of ``f`` (for tests, benches and replay tools)."""
    n = f.T - first if n is None else n
    sl = range(first, first + n)
    png = lambda a: cv2.imencode(".png", a)[1].tobytes()  # noqa: E731
    scale = f.camera.depth_scale
    return FrameBatch(
        task=f.task, demo=f.demo, first=first, total=f.T, fps=f.fps, camera=f.camera, objects=list(f.objects),
        categories=dict(f.categories), rgb=[png(cv2.cvtColor(f.rgb[i], cv2.COLOR_RGB2BGR)) for i in sl],
        depth=[png(np.clip(np.round(f.depth[i] / scale), 0, 65535).astype(np.uint16)) for i in sl],
        masks=[png(f.masks[i]) for i in sl] if f.masks is not None else [], **extra)
