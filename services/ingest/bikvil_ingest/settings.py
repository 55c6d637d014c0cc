"""Ingest settings: every limit and knob, with its default and environment variable.

| variable | setting |
|---|---|
| BIKVIL_INGEST_HOST / BIKVIL_INGEST_PORT | where the HTTP server listens (0.0.0.0:8080) |
| BIKVIL_INGEST_TOKEN | bearer token of every scope (read, upload, operate); generated when empty (see auth.py) |
| BIKVIL_INGEST_READ_TOKEN | optional second token granting only ``read`` |
| BIKVIL_INGEST_AUTH | ``auto`` (token unless open loopback), ``token`` (always) or ``off`` (loopback only) |
| BIKVIL_INGEST_MAX_CONCURRENT_UPLOADS | uploads read at the same time; more get 429 |
| BIKVIL_INGEST_MAX_UPLOAD_MB | largest accepted upload |
| BIKVIL_INGEST_MAX_FORM_EXTRA_BYTES | bytes of a multipart body beyond the file (headers, fields) |
| BIKVIL_INGEST_FRAME_STEP / _MAX_FRAMES / _MAX_WIDTH | downsampling of the frames sent to perception |
| BIKVIL_INGEST_BATCH_FRAMES / _RGB_ENCODING / _JPEG_QUALITY | how frames travel (frames per message, png/jpeg) |
| BIKVIL_INGEST_REPUBLISH_ON_START | re-send demos still waiting when the service starts (1/0) |
| BIKVIL_DATA_DIR | storage root; ingest keeps its files under ``<data>/ingest/`` |
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from bikvil_shared import settings
from bikvil_shared.config import data_dir

MB = 1 << 20


@dataclass
class IngestSettings:
    """Limits and downsampling of the ingest service (defaults suit 640×480 RGB-D demos of ≤ a minute)."""

    host: str = "0.0.0.0"
    """HTTP listen address."""
    port: int = 8080
    """HTTP listen port."""
    token: str = ""
    """Bearer token granting every scope; empty = generated on first start and kept in ``<store>/token``
    (``auth="auto"`` on a loopback host with no token runs open, see :mod:`bikvil_ingest.auth`)."""
    read_token: str = ""
    """Optional bearer token granting only the ``read`` scope."""
    auth: str = "auto"
    """``token``: a token is always required (generated when none is set); ``auto``: as ``token`` unless ``host``
    is a loopback address and no token is set, then open; ``off``: open, refused unless ``host`` is loopback."""
    max_concurrent_uploads: int = 4
    """Uploads read at the same time; one more is answered 429 (each may buffer up to max_upload_bytes)."""
    max_upload_bytes: int = 512 * MB
    """Largest upload (zip or npz) accepted, in bytes."""
    max_form_extra_bytes: int = 64 << 10
    """Bytes an HTTP upload's body may carry beyond the file (part headers, boundaries, the task field);
    the body is read no further than ``max_upload_bytes + max_form_extra_bytes``."""
    max_unpacked_bytes: int = 4096 * MB
    """Largest total uncompressed size of an archive's members (decompression-bomb defence)."""
    max_member_ratio: float = 200.0
    """Largest compression ratio of one archive member larger than ``ratio_floor_bytes`` (bomb defence)."""
    ratio_floor_bytes: int = 1 * MB
    """Members smaller than this are not ratio-checked (tiny JSON files compress a lot, harmlessly)."""
    max_members: int = 20000
    """Most members an archive may hold."""
    frame_step: int = 1
    """Send every n-th frame to perception."""
    max_frames: int = 300
    """Most frames sent per demo; the step grows when a demo has more."""
    max_width: int = 640
    """Frames wider than this are scaled down (intrinsics scaled alike)."""
    rgb_encoding: str = "png"
    """How RGB frames travel to perception: "png" (lossless) or "jpeg" (smaller, faster, lossy)."""
    jpeg_quality: int = 95
    """JPEG quality when rgb_encoding is "jpeg"."""
    batch_frames: int = 8
    """Frames per FrameBatch message."""
    republish_on_start: bool = True
    """On start, re-publish demos still waiting for perception or the learner."""
    handover_timeout_s: float = 10.0
    """Seconds the learner has to acknowledge a handed-over trajectory (it acks once stored on its disk)."""
    retry_base_s: float = 0.5
    """Backoff after the first failed hand-over; doubled (``retry_factor``) per attempt up to ``retry_cap_s``."""
    retry_factor: float = 2.0
    """Growth of the backoff per failed attempt."""
    retry_cap_s: float = 30.0
    """Longest backoff between two hand-over attempts."""
    max_attempts: int = 10
    """Hand-over attempts per stage (perception, learner) before a demo fails with the last reason."""
    perception_deadline_s: float = 600.0
    """Seconds after its frames were sent by which tracking and handpose must have answered; else re-sent."""
    learn_deadline_s: float = 300.0
    """Seconds after the learner stored a demo by which a model naming it must arrive; else handed over again."""
    retry_tick_s: float = 1.0
    """How often the deadlines of the demos are checked."""
    max_revision_step: int = 1000
    """Largest step from the stored model revision to an accepted one (updates missed while ingest was down);
    a forged far-ahead revision is refused (see trust.py)."""
    model_query_timeout_s: float = 1.0
    """How long GET /v1/tasks/{task}/model waits for the learner's answer when no model was seen yet."""
    data_root: Path = Path("data")
    """Storage root (``BIKVIL_DATA_DIR``); ingest writes under ``<data_root>/ingest``."""

    @property
    def store_dir(self) -> Path:
        return Path(self.data_root) / "ingest"

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **override) -> "IngestSettings":
        """Settings by :func:`bikvil_shared.settings.load` (``BIKVIL_INGEST_<FIELD>``, a settings file in
        ``BIKVIL_INGEST_SETTINGS``); ``override`` wins. ValueError names a bad variable."""
        e = os.environ if env is None else env
        override.setdefault("data_root", data_dir(e))
        s = settings.load(cls, "ingest", e, aliases={
            "BIKVIL_INGEST_MAX_UPLOAD_MB": ("max_upload_bytes", lambda v: int(float(v) * MB))}, **override)
        s.check()
        return s

    def check(self) -> None:
        if self.rgb_encoding not in ("png", "jpeg"):
            raise ValueError(f"ingest setting rgb_encoding must be png or jpeg, not {self.rgb_encoding!r}")
        if self.auth not in ("auto", "token", "off"):
            raise ValueError(f"ingest setting auth must be auto, token or off, not {self.auth!r}")
        for attr in ("port", "max_concurrent_uploads", "frame_step", "max_frames", "max_width", "batch_frames",
                     "max_upload_bytes"):
            if getattr(self, attr) < (0 if attr == "port" else 1):
                raise ValueError(f"ingest setting {attr} must be positive, got {getattr(self, attr)}")
        for attr in ("handover_timeout_s", "retry_base_s", "retry_cap_s", "max_attempts", "perception_deadline_s",
                     "learn_deadline_s", "retry_tick_s"):
            if not getattr(self, attr) > 0:
                raise ValueError(f"ingest setting {attr} must be > 0, got {getattr(self, attr)}")
        if not self.retry_factor >= 1:
            raise ValueError(f"ingest setting retry_factor must be >= 1, got {self.retry_factor}")
