"""A demo's frames as arrays: decoding and checking FrameBatch messages, assembling a whole demo.

Images travel as PNG/JPEG bytes (RGB images, decoded to RGB order), depth as 16-bit PNG in depth units
(``camera.depth_scale`` metres per unit, 0 = missing), masks as 8-bit PNG object ids (0 = background,
i = ``objects[i-1]``).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo, FrameBatch


class FrameError(ValueError):
    """A frame or batch that cannot be used; the message names the demo, frame and field."""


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


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    if not data:
        raise FrameError(f"{what} is empty")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise FrameError(f"{what} is not a decodable PNG/JPEG image")
    return img


def decode_batch(b: FrameBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """rgb (n,H,W,3) uint8, depth (n,H,W) float32 m, masks (n,H,W) uint8 or None; FrameError on bad frames."""
    where = f"demo {b.task}/{b.demo}"
    n = len(b.rgb)
    if len(b.depth) != n:
        raise FrameError(f"{where} batch at {b.first}: {n} rgb images but {len(b.depth)} depth images")
    if b.masks and len(b.masks) != n:
        raise FrameError(f"{where} batch at {b.first}: {n} rgb images but {len(b.masks)} masks")
    if b.first < 0 or b.total < 1 or b.first + n > b.total:
        raise FrameError(f"{where}: batch frames {b.first}..{b.first + n - 1} outside 0..{b.total - 1}")
    H, W = b.camera.height, b.camera.width
    rgbs, depths, masks = [], [], []
    for i in range(n):
        fr = f"{where} frame {b.first + i}"
        bgr = _decode(b.rgb[i], cv2.IMREAD_COLOR, f"{fr}: rgb")
        d = _decode(b.depth[i], cv2.IMREAD_UNCHANGED, f"{fr}: depth")
        if d.ndim != 2 or d.dtype != np.uint16:
            raise FrameError(f"{fr}: depth must be a 16-bit single-channel PNG, got {d.dtype} {d.shape}")
        for name, img in (("rgb", bgr), ("depth", d)):
            if img.shape[:2] != (H, W):
                raise FrameError(f"{fr}: {name} is {img.shape[1]}x{img.shape[0]} but camera says {W}x{H}")
        rgbs.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        depths.append(d.astype(np.float32) * np.float32(b.camera.depth_scale))
        if b.masks:
            m = _decode(b.masks[i], cv2.IMREAD_UNCHANGED, f"{fr}: mask")
            if m.ndim != 2 or m.shape != (H, W):
                raise FrameError(f"{fr}: mask must be a {W}x{H} single-channel image, got {m.shape}")
            masks.append(m.astype(np.uint8))
    return np.stack(rgbs), np.stack(depths), (np.stack(masks) if b.masks else None)


class DemoAssembler:
    """Collects the FrameBatches of one demo until frames 0..total-1 are all there.

    Batches may come in any order; a repeated batch replaces the frames it carries. Every batch must
    agree with the first on total, camera, objects and whether masks are sent.
    """

    def __init__(self, first: FrameBatch, max_frames: int = 5000):
        if first.total > max_frames:
            raise FrameError(f"demo {first.task}/{first.demo}: {first.total} frames, more than the limit {max_frames}")
        self.head = first
        self.rgb: dict[int, np.ndarray] = {}
        self.depth: dict[int, np.ndarray] = {}
        self.masks: dict[int, np.ndarray] = {}

    def add(self, b: FrameBatch) -> bool:
        """Add a batch (FrameError if it disagrees or holds bad frames); True once the demo is complete."""
        h, where = self.head, f"demo {b.task}/{b.demo}"
        for name in ("total", "camera", "objects"):
            if getattr(b, name) != getattr(h, name):
                raise FrameError(f"{where} batch at {b.first}: {name} differs from the first batch")
        if bool(b.masks) != bool(h.masks):
            raise FrameError(f"{where} batch at {b.first}: masks sent in some batches but not in others")
        rgb, depth, masks = decode_batch(b)
        for i in range(rgb.shape[0]):
            self.rgb[b.first + i] = rgb[i]
            self.depth[b.first + i] = depth[i]
            if masks is not None:
                self.masks[b.first + i] = masks[i]
        return self.complete

    @property
    def complete(self) -> bool:
        return len(self.rgb) == self.head.total

    def frames(self) -> DemoFrames:
        h = self.head
        idx = range(h.total)
        f = DemoFrames(task=h.task, demo=h.demo, fps=h.fps, camera=h.camera, objects=list(h.objects),
                       categories=dict(h.categories), rgb=np.stack([self.rgb[i] for i in idx]),
                       depth=np.stack([self.depth[i] for i in idx]),
                       masks=np.stack([self.masks[i] for i in idx]) if self.masks else None)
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
