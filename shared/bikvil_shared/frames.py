"""One FrameBatch assembler for perception (tracking and handpose): batches of a demo in, all its frames out.

Behaviour (the same for every service):

- batches may come in any order; a batch sent again replaces the frames it carries;
- a batch whose ``total``, ``camera``, ``objects`` or mask presence differs from the demo's first batch means
  the demo was sent again with other settings: the demo **starts over** from that batch;
- a demo is complete when frames 0 .. total−1 are all in; :meth:`DemoFrameBuffer.decode` then decodes them:
  RGB (T, H, W, 3) uint8, depth (T, H, W) float32 **metres with NaN where the sensor gave 0**, masks
  (T, H, W) uint8 object ids (0 background, i = ``objects[i−1]``) or None; any bad image raises
  :class:`FrameError` naming the demo, the frame and the field;
- :class:`FrameAssembler` keeps at most ``max_pending`` unfinished demos (the oldest is dropped) and drops a
  demo whose frames stopped arriving for ``timeout_s``; a demo of more than ``max_frames`` frames is refused.

Counts and indices within a batch are checked by the decoder already (``bikvil_proto.perception.FrameBatch``).
Encoded images are kept until the demo is complete (a 640×480 PNG frame is ~0.5 MB, decoded ~2 MB).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from bikvil_proto.perception import FrameBatch

from .camera import PinholeCamera


class FrameError(ValueError):
    """A frame or batch that cannot be used; the message names the demo, frame and field."""


@dataclass
class DemoImages:
    """All frames of one demo, decoded (see the module docstring for units and missing depth)."""

    task: str
    demo: str
    fps: float
    camera: PinholeCamera
    objects: list[str]
    categories: dict[str, str]
    hands: list[str]
    rgb: np.ndarray
    depth: np.ndarray
    masks: np.ndarray | None

    @property
    def T(self) -> int:
        return int(self.rgb.shape[0])


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    import cv2
    if not data:
        raise FrameError(f"{what} is empty")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise FrameError(f"{what} is not a decodable PNG/JPEG image")
    return img


def decode_rgb(data: bytes, what: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a PNG/JPEG; ``size`` (W, H) checked when given."""
    import cv2
    img = _decode(data, cv2.IMREAD_COLOR, what)
    _check_size(img, size, what)
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth(data: bytes, depth_scale: float, what: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) float32 metres of a 16-bit PNG in depth units, NaN where the sensor gave 0."""
    import cv2
    img = _decode(data, cv2.IMREAD_UNCHANGED, what)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise FrameError(f"{what} must be a 16-bit single-channel PNG, got {img.dtype} {img.shape}")
    _check_size(img, size, what)
    d = img.astype(np.float32) * np.float32(depth_scale)
    d[img == 0] = np.nan
    return d


def decode_mask(data: bytes, what: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) uint8 object ids of an 8-bit single-channel PNG."""
    import cv2
    img = _decode(data, cv2.IMREAD_UNCHANGED, what)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise FrameError(f"{what} must be an 8-bit single-channel PNG, got {img.dtype} {img.shape}")
    _check_size(img, size, what)
    return img


def _check_size(img: np.ndarray, size: tuple[int, int] | None, what: str) -> None:
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise FrameError(f"{what} is {img.shape[1]}x{img.shape[0]} but the camera says {size[0]}x{size[1]}")


@dataclass
class DemoFrameBuffer:
    """The encoded frames of one demo as they arrive (see the module docstring)."""

    head: FrameBatch
    rgb: dict[int, bytes] = field(default_factory=dict)
    depth: dict[int, bytes] = field(default_factory=dict)
    masks: dict[int, bytes] = field(default_factory=dict)
    restarts: int = 0
    seen: float = field(default_factory=time.monotonic)

    def add(self, b: FrameBatch) -> bool:
        """Add a batch (starting over when the demo's settings changed); True once the demo is complete."""
        h = self.head
        if (b.total, b.camera, b.objects, bool(b.masks)) != (h.total, h.camera, h.objects, bool(h.masks)):
            self.head, self.restarts = b, self.restarts + 1
            self.rgb.clear(), self.depth.clear(), self.masks.clear()
        for i in range(len(b.rgb)):
            self.rgb[b.first + i] = b.rgb[i]
            self.depth[b.first + i] = b.depth[i]
            if b.masks:
                self.masks[b.first + i] = b.masks[i]
        self.seen = time.monotonic()
        return self.complete

    @property
    def complete(self) -> bool:
        return len(self.rgb) == self.head.total

    def decode(self) -> DemoImages:
        """All frames decoded (FrameError naming the frame and field on a bad image)."""
        h = self.head
        if not self.complete:
            raise FrameError(f"demo {h.task}/{h.demo}: {len(self.rgb)} of {h.total} frames arrived")
        cam = PinholeCamera.from_info(h.camera)
        where, size = f"demo {h.task}/{h.demo}", (cam.width, cam.height)
        rgb = np.stack([decode_rgb(self.rgb[t], f"{where} frame {t}: rgb", size) for t in range(h.total)])
        depth = np.stack([decode_depth(self.depth[t], cam.depth_scale, f"{where} frame {t}: depth", size)
                          for t in range(h.total)])
        masks = None
        if self.masks:
            masks = np.stack([decode_mask(self.masks[t], f"{where} frame {t}: mask", size) for t in range(h.total)])
            if int(masks.max()) > len(h.objects):
                raise FrameError(f"{where}: mask id {int(masks.max())} but only {len(h.objects)} objects")
        return DemoImages(task=h.task, demo=h.demo, fps=h.fps, camera=cam, objects=list(h.objects),
                          categories=dict(h.categories), hands=list(h.hands), rgb=rgb, depth=depth, masks=masks)


class FrameAssembler:
    """The demos whose frames are arriving, by (task, demo); thread-safe."""

    def __init__(self, max_frames: int = 5000, max_pending: int = 8, timeout_s: float = 900.0):
        self.max_frames, self.max_pending, self.timeout_s = max_frames, max_pending, timeout_s
        self._demos: dict[tuple[str, str], DemoFrameBuffer] = {}
        self._lock = threading.Lock()
        self.dropped: list[tuple[str, str]] = []   #: demos dropped unfinished (too many pending, or stale)

    def add(self, b: FrameBatch) -> DemoFrameBuffer:
        """Add a batch; the demo's buffer (``.complete`` once all frames are in: it is then forgotten here).
        FrameError when the demo has more than ``max_frames`` frames."""
        if b.total > self.max_frames:
            raise FrameError(f"demo {b.task}/{b.demo}: {b.total} frames, more than the limit {self.max_frames}")
        k = (b.task, b.demo)
        with self._lock:
            now = time.monotonic()
            for old in [d for d, buf in self._demos.items() if d != k and now - buf.seen > self.timeout_s]:
                del self._demos[old]
                self.dropped.append(old)
            buf = self._demos.get(k)
            if buf is None:
                while len(self._demos) >= self.max_pending:
                    old = next(iter(self._demos))
                    del self._demos[old]
                    self.dropped.append(old)
                buf = self._demos[k] = DemoFrameBuffer(head=b)
            if buf.add(b):
                del self._demos[k]
            return buf

    def pending(self) -> list[tuple[str, str]]:
        with self._lock:
            return list(self._demos)


def assemble(batches: list[FrameBatch]) -> DemoImages:
    """The decoded frames of one demo from all its batches (tools, tests, benches); FrameError if incomplete."""
    if not batches:
        raise FrameError("no frame batches")
    buf = DemoFrameBuffer(head=batches[0])
    for b in batches:
        buf.add(b)
    return buf.decode()
