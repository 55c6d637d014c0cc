"""Demonstration messages: uploads, acceptance, and the per-demo 3-D trajectories the learner consumes.

Frames: positions are metres in the demo's camera frame (x right, y down, z forward, OpenCV).
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from .common import Header, Message, Name, NDArray

HAND_NAMES = ("left_hand", "right_hand")

#: where a demo is in the pipeline: accepted (stored) → tracking / handpose (perception running) → trajectory
#: (assembled, sent to the learner) → learned (in a task model); failed (with the reason) from any of them
DemoStage = Literal["accepted", "tracking", "handpose", "trajectory", "learned", "failed"]
DemoKind = Literal["bundle", "trajectory"]
#: stages a demo has finished (``DemoStatus.stages_done``)
DoneStage = Literal["tracking", "handpose", "trajectory"]


class DemoTrajectory(Message, tag="demo.trajectory.v2"):
    """All 3-D trajectories of one demo (the bus form of the trajectory ``.npz``).

    - ``time``: (T,) float, seconds from the segment start
    - ``points[object]``: (T, P, 3) float32, metres, camera frame; point i is the same
      physical point of that object in every demo of the task
    - ``hands[left_hand|right_hand]``: (T, 21, 3) float32, MANO/MediaPipe joint order, NaN rows where not detected;
      a hand absent from the demo has no key
    - ``canonical[object]``: optional (P, 3) canonical shape of the object (object frame, metres)
    - ``categories[object]``: object category (e.g. ``cup``)
    """

    task: Name
    demo: Name
    time: NDArray
    points: dict[Name, NDArray]
    hands: dict[Literal["left_hand", "right_hand"], NDArray] = {}
    canonical: dict[Name, NDArray] = {}
    categories: dict[Name, str] = {}
    header: Header = msgspec.field(default_factory=Header)


class DemoUpload(Message, tag="demo.upload.v1"):
    """An upload over Zenoh (query payload to ``bikvil/ingest/upload``): a bundle zip or a trajectory npz."""

    task: str
    filename: str
    data: bytes
    token: str = ""
    header: Header = msgspec.field(default_factory=Header)


class DemoStatus(Message, tag="demo.status.v2"):
    """Where an accepted demo is in the pipeline (:data:`DemoStage`), on ``bikvil/demo/<task>/<demo>/status``.

    The one way a failure travels: any service that gives up on a demo publishes ``stage="failed"`` with the
    reason in ``message`` and its own name in ``service``; ingest (which owns the demo's record) marks it failed.
    ``sha256``: the upload's digest (empty when the sender does not know it).
    """

    task: Name
    demo: Name
    stage: DemoStage
    sha256: Annotated[str, msgspec.Meta(pattern=r"^([0-9a-f]{64})?$")] = ""
    kind: DemoKind = "bundle"
    service: str = ""
    message: str = ""
    stages_done: list[DoneStage] = []
    header: Header = msgspec.field(default_factory=Header)

    @classmethod
    def failure(cls, task: str, demo: str, service: str, message: str, source: str = "") -> "DemoStatus":
        """What a service publishes when it gives up on a demo."""
        return cls(task=task, demo=demo, stage="failed", service=service, message=message,
                   header=Header(source=source or service))


class DemoInventory(Message, tag="demo.inventory.v1"):
    """The learner's reconciliation request to ingest (``bikvil/ingest/reconcile``): the demos it holds per task.
    Ingest hands over again every demo whose trajectory is ready but that is missing here, and answers with an
    Ack whose ``detail["resent"]`` lists them."""

    have: dict[Name, list[Name]] = {}
    header: Header = msgspec.field(default_factory=Header)
