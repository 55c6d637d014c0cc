"""Perception messages: frames sent to tracking and handpose, and what they give back.

Pixel coordinates: (u, v) = (column, row), origin at the top-left pixel centre.
Camera: pinhole intrinsics (fx, fy, cx, cy) in pixels; 3-D in metres in the camera frame (OpenCV: x right, y down, z forward).
"""
from __future__ import annotations

import msgspec

from .common import Header, Message, NDArray


class CameraInfo(msgspec.Struct, kw_only=True):
    """Pinhole camera: ``width``×``height`` pixels, focal lengths and principal point in pixels;
    ``depth_scale``: metres per depth unit (0.001 for 16-bit millimetres)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001


class FrameBatch(Message, tag="perception.frames.v1"):
    """A run of frames of one demo, ``first`` .. ``first + n - 1`` of ``total``.

    ``rgb``: list of encoded images (PNG or JPEG bytes, ``rgb_encoding``); ``depth``: list of 16-bit PNG
    bytes in depth units; ``masks``: optional list of 8-bit PNG object-id images (0 = background,
    i = ``objects[i-1]``).
    """

    task: str
    demo: str
    first: int
    total: int
    fps: float
    camera: CameraInfo
    objects: list[str]
    rgb: list[bytes]
    depth: list[bytes]
    rgb_encoding: str = "png"
    masks: list[bytes] = []
    categories: dict[str, str] = {}
    hands: list[str] = []  # hands expected in the demo
    #: True when ingest already has the demo's hand keypoints (from the bundle): handpose skips the demo
    hands_given: bool = False
    header: Header = msgspec.field(default_factory=Header)


class ObjectTracks(Message, tag="perception.objects.v1"):
    """Tracking's result for one demo: per object, candidate points (T, P, 3) float32 metres camera frame,
    ``valid`` (T, P) bool (False where occluded and frozen), ``canonical`` (P, 3) the category's canonical points."""

    task: str
    demo: str
    time: NDArray
    points: dict[str, NDArray]
    valid: dict[str, NDArray] = {}
    canonical: dict[str, NDArray] = {}
    categories: dict[str, str] = {}
    header: Header = msgspec.field(default_factory=Header)


class HandTracks(Message, tag="perception.hands.v1"):
    """Handpose's result for one demo: per hand (``left_hand``/``right_hand``) (T, 21, 3) float32 metres,
    camera frame, NaN rows where not detected; ``score`` (T,) detection confidence."""

    task: str
    demo: str
    time: NDArray
    hands: dict[str, NDArray]
    score: dict[str, NDArray] = {}
    header: Header = msgspec.field(default_factory=Header)
