"""Perception messages: frames sent to tracking and handpose, and what they give back.

Pixel coordinates: (u, v) = (column, row), origin at the top-left pixel centre.
Camera: pinhole intrinsics (fx, fy, cx, cy) in pixels; 3-D in metres in the camera frame (OpenCV: x right, y down, z forward).
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from .common import Finite, Header, Message, Name, NDArray, Positive

Pixels = Annotated[int, msgspec.Meta(ge=1, le=16384)]
FrameIndex = Annotated[int, msgspec.Meta(ge=0, le=1_000_000)]


class CameraInfo(msgspec.Struct, kw_only=True):
    """Pinhole camera: ``width``×``height`` pixels, focal lengths and principal point in pixels;
    ``depth_scale``: metres per depth unit (0.001 for 16-bit millimetres)."""

    width: Pixels
    height: Pixels
    fx: Positive
    fy: Positive
    cx: Finite
    cy: Finite
    depth_scale: Positive = 0.001


class FrameBatch(Message, tag="perception.frames.v2"):
    """A run of frames of one demo, ``first`` .. ``first + n - 1`` of ``total``.

    ``rgb``: list of encoded images (PNG or JPEG bytes, ``rgb_encoding``); ``depth``: list of 16-bit PNG
    bytes in depth units; ``masks``: optional list of 8-bit PNG object-id images (0 = background,
    i = ``objects[i-1]``).
    """

    task: Name
    demo: Name
    first: FrameIndex
    total: Annotated[int, msgspec.Meta(ge=1, le=1_000_000)]
    fps: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0)]
    camera: CameraInfo
    objects: list[Name]
    rgb: list[bytes]
    depth: list[bytes]
    rgb_encoding: Literal["png", "jpeg"] = "png"
    masks: list[bytes] = []
    categories: dict[Name, str] = {}
    hands: list[Literal["left_hand", "right_hand"]] = []  # hands expected in the demo
    #: True when ingest already has the demo's hand keypoints (from the bundle): handpose skips the demo
    hands_given: bool = False
    header: Header = msgspec.field(default_factory=Header)

    def __post_init__(self) -> None:
        n = len(self.rgb)
        if len(self.depth) != n or (self.masks and len(self.masks) != n):
            raise ValueError(f"{n} rgb images but {len(self.depth)} depth and {len(self.masks)} mask images")
        if self.first + n > self.total:
            raise ValueError(f"frames {self.first}..{self.first + n - 1} lie beyond total {self.total}")


class ObjectTracks(Message, tag="perception.objects.v2"):
    """Tracking's result for one demo: per object, candidate points (T, P, 3) float32 metres camera frame,
    ``valid`` (T, P) bool (False where occluded and frozen), ``canonical`` (P, 3) the category's canonical points."""

    task: Name
    demo: Name
    time: NDArray
    points: dict[Name, NDArray]
    valid: dict[Name, NDArray] = {}
    canonical: dict[Name, NDArray] = {}
    categories: dict[Name, str] = {}
    header: Header = msgspec.field(default_factory=Header)


class HandTracks(Message, tag="perception.hands.v2"):
    """Handpose's result for one demo: per hand (``left_hand``/``right_hand``) (T, 21, 3) float32 metres,
    camera frame, NaN rows where not detected; ``score`` (T,) detection confidence."""

    task: Name
    demo: Name
    time: NDArray
    hands: dict[Literal["left_hand", "right_hand"], NDArray]
    score: dict[Literal["left_hand", "right_hand"], NDArray] = {}
    header: Header = msgspec.field(default_factory=Header)


class SceneRequest(Message, tag="perception.scene_request.v1"):
    """Query to scene perception on ``bikvil/scene/<task>/perceive``: one RGB-D snapshot of a new scene
    (``frame``: a one-frame FrameBatch, PNG rgb and 16-bit depth), the camera's pose in the robot base frame
    (``base_from_camera``: 16 numbers, row-major, camera (OpenCV axes) → base). Answered by a
    ``controller.Scene`` (poses in the base frame, ``base_from_world`` the identity) or an ErrorReply."""

    task: Name
    frame: FrameBatch
    base_from_camera: Annotated[list[Finite], msgspec.Meta(min_length=16, max_length=16)]
    header: Header = msgspec.field(default_factory=Header)
