"""Turning a demo's frames into FrameBatch messages for perception (pure: arrays in, messages out).

Downsampling: every ``step``-th frame, where step = max(frame_step, ceil(N / max_frames)); frames wider than
``max_width`` are scaled by s = max_width / width (RGB area-averaged, depth and masks nearest-neighbour so no
depth is invented at edges), and the intrinsics scale alike: fx' = s·fx, cx' = s·(cx + ½) − ½ (pixel centres).
The frame rate sent is fps / step, so time = (first + i) / fps' for the i-th frame of a batch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Iterator

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo, FrameBatch

#: 16-bit depth saturates here (mm)
MAX_DEPTH_UNITS = 65535


@dataclass
class Plan:
    """Which frames are sent and how: source frame ``indices``, output size and camera, frame rate."""

    indices: list[int]
    step: int
    scale: float
    camera: CameraInfo
    fps: float


def plan(n_frames: int, fps: float, camera: CameraInfo, frame_step: int, max_frames: int, max_width: int) -> Plan:
    """The downsampling plan of a demo with ``n_frames`` frames."""
    step = max(int(frame_step), math.ceil(n_frames / max(int(max_frames), 1)), 1)
    indices = list(range(0, n_frames, step))
    scale = min(1.0, max_width / camera.width)
    w, h = round(camera.width * scale), round(camera.height * scale)
    cam = CameraInfo(width=w, height=h, fx=camera.fx * w / camera.width, fy=camera.fy * h / camera.height,
                     cx=(camera.cx + 0.5) * w / camera.width - 0.5, cy=(camera.cy + 0.5) * h / camera.height - 0.5,
                     depth_scale=0.001)
    return Plan(indices=indices, step=step, scale=scale, camera=cam, fps=float(fps) / step)


#: PNG options: fast deflate; run-length strategy for colour images (about 2x faster, ~same size on renders)
_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]
_PNG_RGB = _PNG + [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def encode_png(img: np.ndarray, what: str, params=_PNG) -> bytes:
    ok, buf = cv2.imencode(".png", img, params)
    if not ok:
        raise ValueError(f"{what}: PNG encoding failed")
    return buf.tobytes()


def encode_rgb(rgb: np.ndarray, encoding: str = "png", jpeg_quality: int = 95) -> bytes:
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2BGR)
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise ValueError("rgb: JPEG encoding failed")
        return buf.tobytes()
    return encode_png(bgr, "rgb", _PNG_RGB)


def encode_frame(rgb: np.ndarray, depth_m: np.ndarray, mask: np.ndarray | None, cam: CameraInfo,
                 rgb_encoding: str = "png", jpeg_quality: int = 95) -> tuple[bytes, bytes, bytes | None]:
    """Bytes of one frame at the plan's size: RGB (PNG or JPEG), depth (16-bit PNG, mm, 0 = unknown), mask
    (8-bit PNG)."""
    size = (cam.width, cam.height)
    if rgb.shape[1] != cam.width or rgb.shape[0] != cam.height:
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        depth_m = cv2.resize(depth_m, size, interpolation=cv2.INTER_NEAREST)
        if mask is not None:
            mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
    d = np.nan_to_num(np.asarray(depth_m, np.float64), nan=0.0, posinf=0.0, neginf=0.0) / cam.depth_scale
    d = np.clip(np.rint(d), 0, MAX_DEPTH_UNITS).astype(np.uint16)
    return encode_rgb(rgb, rgb_encoding, jpeg_quality), encode_png(d, "depth"), (encode_png(np.asarray(mask, np.uint8), "mask") if mask is not None
                                             else None)


def batches(task: str, demo: str, p: Plan, frames: Iterable[tuple], objects: list[str], categories: dict[str, str],
            hands: list[str], batch_frames: int, hands_given: bool = False, rgb_encoding: str = "png",
            jpeg_quality: int = 95) -> Iterator[FrameBatch]:
    """FrameBatch messages of ``batch_frames`` frames each, in order, from ``(index, rgb, depth, mask)`` or
    ``(index, rgb, depth, mask, png)``: ``png`` = the frame's stored (rgb, depth, mask) PNG bytes holding exactly
    those images (depth in mm) are sent as they are when the plan keeps the size and the encoding is PNG (no
    decode-encode round trip: the same pixels); otherwise the arrays are encoded."""
    total = len(p.indices)
    rgb, depth, masks, first, sent = [], [], [], 0, 0

    def flush() -> FrameBatch:
        return FrameBatch(task=task, demo=demo, first=first, total=total, fps=p.fps, camera=p.camera,
                          objects=list(objects), rgb=list(rgb), depth=list(depth),
                          masks=list(masks) if len(masks) == len(rgb) else [], categories=dict(categories),
                          hands=list(hands), hands_given=hands_given, rgb_encoding=rgb_encoding)

    for item in frames:
        _index, c, d, m = item[:4]
        png = item[4] if len(item) > 4 else None
        if png is not None and p.scale == 1.0 and rgb_encoding == "png":
            r, dd, mm = png                  # decoded and checked already: the stored PNGs travel as they are
        else:
            r, dd, mm = encode_frame(c, d, m, p.camera, rgb_encoding, jpeg_quality)
        rgb.append(r)
        depth.append(dd)
        if mm is not None:
            masks.append(mm)
        sent += 1
        if len(rgb) == batch_frames:
            yield flush()
            first, rgb, depth, masks = sent, [], [], []
    if rgb:
        yield flush()
    if sent != total:
        raise ValueError(f"demo {task}/{demo}: the bundle gave {sent} of the {total} planned frames")
