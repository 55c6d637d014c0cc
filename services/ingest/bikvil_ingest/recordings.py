"""Uploads that are camera recordings (Azure Kinect MKV, RealSense .bag, ROS 2 bag zip / .db3 / .mcap), told
from bundles by their content, converted into a demo bundle by :mod:`bikvil_shared.recordings` before the usual
bundle checks. What a recording does not say comes in optional form fields (see :data:`FIELDS`).

A refused recording is a 400 ``bad_recording`` (413 ``too_large`` over a :class:`RecordingLimits` limit) naming
the upload, the stream/topic and the problem; nothing is stored. The stored demo is the converted bundle; its
sha256 (duplicate detection) is that of the uploaded recording.
"""
from __future__ import annotations

import hashlib

from bikvil_shared.recordings import (RECORDING_KINDS, ImportOptions, RecordingError, RecordingLimits,
                                      detect_bytes, import_bytes, parse_objects)
from bikvil_shared.recordings.common import RecordingLimitError

from .errors import IngestError, bad
from .settings import IngestSettings
from .validate import check_task

#: form fields of POST /v1/demos used for recordings: objects ("name:category,..."), hands ("left_hand,..."),
#: start / end (seconds), color_topic / depth_topic / info_topic (ROS topics)
FIELDS = ("objects", "hands", "start", "end", "color_topic", "depth_topic", "info_topic")


def is_recording(data: bytes) -> bool:
    return detect_bytes(data[:64], data) in RECORDING_KINDS


def _seconds(fields: dict, key: str) -> float | None:
    v = fields.get(key)
    if v in (None, ""):
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        raise bad("bad_field", f"form field {key!r} must be seconds, got {str(v)[:40]!r}", key) from None


def to_bundle(task: str | None, filename: str, data: bytes, fields: dict | None,
              s: IngestSettings) -> tuple[bytes, str]:
    """(bundle zip bytes, sha256 of the recording) for a recording upload; IngestError when it is refused."""
    f = {k: v for k, v in (fields or {}).items() if k in FIELDS and isinstance(v, str)}
    task = check_task(task)
    if len(data) > s.max_upload_bytes:
        raise IngestError(413, "too_large", f"{filename}: {len(data)} bytes exceeds the limit of "
                          f"{s.max_upload_bytes} bytes", filename)
    try:
        limits = RecordingLimits.from_env()
        o = ImportOptions(task=task, objects=parse_objects(f["objects"], "form field 'objects'")
                          if f.get("objects") else [], start=_seconds(f, "start"), end=_seconds(f, "end"),
                          color_topic=f.get("color_topic") or None, depth_topic=f.get("depth_topic") or None,
                          info_topic=f.get("info_topic") or None, limits=limits)
        if f.get("hands") is not None:
            o.hands = [h.strip() for h in f["hands"].split(",") if h.strip()]
        bundle, _res = import_bytes(data, filename, o)
    except RecordingLimitError as e:
        raise IngestError(413, "too_large", str(e), filename) from None
    except (RecordingError, ValueError) as e:
        raise bad("bad_recording", str(e), filename) from None
    return bundle, hashlib.sha256(data).hexdigest()
