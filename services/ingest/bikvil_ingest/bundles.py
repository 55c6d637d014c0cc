"""The few things ingest needs from a demo bundle, through :mod:`bikvil_shared.bundle` (which owns the format,
see docs/bundle.md), with every :class:`BundleError` turned into a 400 naming the file inside the bundle."""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from bikvil_proto.perception import CameraInfo
from bikvil_shared.bundle import Bundle, BundleError, open_bundle

from .errors import IngestError, bad


def _where(message: str, label: str) -> str:
    """The bundle member a BundleError message names (``<label>: <member>: ...``), else the label."""
    parts = message.split(": ")
    return f"{label}:{parts[1]}" if len(parts) > 2 else label


def open_checked(source: bytes | Path, label: str) -> Bundle:
    """Open and validate a bundle; IngestError (400 bad_bundle) naming the member and problem."""
    try:
        return open_bundle(source)
    except BundleError as e:
        msg = str(e).replace("<uploaded zip>", label)
        if isinstance(source, Path):
            msg = msg.replace(str(source), label)
        raise bad("bad_bundle", msg, _where(msg, label)) from None


def meta_get(b: Bundle, key: str):
    return getattr(b.meta, key, None)


def segment(b: Bundle) -> tuple[int, int]:
    """The task segment [start, end) of the bundle's frames."""
    return tuple(b.meta.segment)  # type: ignore[return-value]


def frame_count(b: Bundle) -> int:
    """Frames in the task segment (what perception gets)."""
    s, e = segment(b)
    return e - s


def fps(b: Bundle) -> float:
    return float(b.meta.fps)


def camera(b: Bundle) -> CameraInfo:
    c = b.camera
    return CameraInfo(width=int(c.width), height=int(c.height), fx=float(c.fx), fy=float(c.fy), cx=float(c.cx),
                      cy=float(c.cy), depth_scale=float(c.depth_scale))


def object_names(b: Bundle) -> list[str]:
    return [n for n, _c in b.meta.objects]


def categories(b: Bundle) -> dict[str, str]:
    return dict(b.meta.objects)


def hand_names(b: Bundle) -> list[str]:
    return list(b.meta.hands)


def hand_keypoints(b: Bundle, label: str) -> dict[str, np.ndarray]:
    """Hand keypoints shipped in hands.npz, cut to the task segment: hand → (n, 21, 3) metres."""
    s, e = segment(b)
    return {k: np.asarray(v)[s:e] for k, v in b.hands.items()}


def iter_frames(b: Bundle, n: int, step: int, label: str) -> Iterator[tuple[int, np.ndarray, np.ndarray, object,
                                                                          tuple | None]]:
    """Frames of the segment, every ``step``-th, indices relative to the segment start, each with its PNG files
    when they can travel as stored (``Bundle.png_frames``); BundleError → 400."""
    s, _e = segment(b)
    try:
        for i, rgb, depth, mask, png in b.png_frames(s, s + n, step):
            yield i - s, rgb, depth, mask, png
    except BundleError as e:
        raise IngestError(400, "bad_bundle", str(e).replace("<uploaded zip>", label), label) from None
