"""Convert a msgpack recording into one Foxglove can open: JSON channels with JSON Schema.

Every known message becomes JSON (``msgspec.json``: bytes and arrays' raw data as base64, as the
schema says); the RGB images of FrameBatch messages become extra ``foxglove.CompressedImage``
channels ``<key>/rgb``. Payloads that do not decode are carried over as ``{"raw_base64": ...}``.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Callable

import msgspec
from mcap.writer import CompressionType, Writer

from bikvil_proto import decode
from bikvil_proto.codec import DecodeError, all_messages

from .mcapio import read, recordings

COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
RAW_SCHEMA = {"title": "bikvil.raw", "type": "object",
              "properties": {"raw_base64": {"type": "string", "contentEncoding": "base64"}}}


def export(src: str | Path, dst: str | Path, on_message: Callable[[int], None] | None = None) -> int:
    """Write ``dst`` (MCAP, JSON encoding) from the recording(s) at ``src``; returns the message count."""
    by_tag = {c.__struct_config__.tag: c for c in all_messages()}
    n = 0
    with open(dst, "wb") as fh:
        w = Writer(fh, compression=CompressionType.LZ4)
        w.start(profile="", library="bikvil-export-foxglove")
        schemas: dict[str, int] = {}
        channels: dict[tuple[str, str], int] = {}

        def channel(topic: str, name: str, schema: dict) -> int:
            if name not in schemas:
                schemas[name] = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            if (topic, name) not in channels:
                channels[(topic, name)] = w.register_channel(topic=topic, message_encoding="json",
                                                             schema_id=schemas[name])
            return channels[(topic, name)]

        for f in recordings(src):
            for rec in read(f):
                cls = by_tag.get(rec.type)
                msg = None
                if cls is not None:
                    try:
                        msg = decode(rec.data, cls)
                    except DecodeError:
                        msg = None
                if msg is None:
                    cid = channel(rec.key, "bikvil.raw", RAW_SCHEMA)
                    data = json.dumps({"raw_base64": base64.b64encode(rec.data).decode()}).encode()
                else:
                    cid = channel(rec.key, rec.type, msgspec.json.schema(cls))
                    data = msgspec.json.encode(msg)
                w.add_message(cid, log_time=rec.log_time, publish_time=rec.publish_time, data=data)
                n += 1
                if rec.type == "perception.frames.v1" and msg is not None:
                    icid = channel(rec.key + "/rgb", "foxglove.CompressedImage", COMPRESSED_IMAGE_SCHEMA)
                    for i, img in enumerate(msg.rgb):
                        t = rec.log_time + i  # keep frames of one batch ordered
                        w.add_message(icid, log_time=t, publish_time=t, data=json.dumps({
                            "timestamp": {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000},
                            "frame_id": f"{msg.demo}/camera", "format": msg.rgb_encoding,
                            "data": base64.b64encode(img).decode()}).encode())
                        n += 1
                if on_message:
                    on_message(n)
        w.finish()
    return n
