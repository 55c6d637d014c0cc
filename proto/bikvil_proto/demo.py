"""Demonstration messages: uploads, acceptance, and the per-demo 3-D trajectories the learner consumes.

Frames: positions are metres in the demo's camera frame (x right, y down, z forward, OpenCV).
"""
from __future__ import annotations

import msgspec

from .common import Header, Message, NDArray

HAND_NAMES = ("left_hand", "right_hand")


class DemoTrajectory(Message, tag="demo.trajectory.v1"):
    """All 3-D trajectories of one demo (the bus form of the trajectory ``.npz``).

    - ``time``: (T,) float, seconds from the segment start
    - ``points[object]``: (T, P, 3) float32, metres, camera frame; point i is the same
      physical point of that object in every demo of the task
    - ``hands[left_hand|right_hand]``: (T, 21, 3) float32, MANO/MediaPipe joint order, NaN rows where not detected;
      a hand absent from the demo has no key
    - ``canonical[object]``: optional (P, 3) canonical shape of the object (object frame, metres)
    - ``categories[object]``: object category (e.g. ``cup``)
    """

    task: str
    demo: str
    time: NDArray
    points: dict[str, NDArray]
    hands: dict[str, NDArray] = {}
    canonical: dict[str, NDArray] = {}
    categories: dict[str, str] = {}
    header: Header = msgspec.field(default_factory=Header)


class DemoUpload(Message, tag="demo.upload.v1"):
    """An upload over Zenoh (query payload to ``bikvil/ingest/upload``): a bundle zip or a trajectory npz."""

    task: str
    filename: str
    data: bytes
    token: str = ""
    header: Header = msgspec.field(default_factory=Header)


class DemoStatus(Message, tag="demo.status.v1"):
    """Where an accepted demo is in the pipeline. ``stage``: accepted|tracking|handpose|trajectory|learned|failed."""

    task: str
    demo: str
    sha256: str
    stage: str
    kind: str = "bundle"  # bundle | trajectory
    message: str = ""
    stages_done: list[str] = []
    header: Header = msgspec.field(default_factory=Header)
