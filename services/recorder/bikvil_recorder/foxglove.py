"""Convert a msgpack recording into one Foxglove can open: JSON channels with JSON Schema.

The channels and schemas are those of :mod:`bikvil_shared.foxglove` (the live bridge uses the same): every
known message as JSON on its key (bytes and arrays' raw data as base64, as the schema says), the RGB images of
FrameBatch messages as ``foxglove.CompressedImage`` on ``<key>/rgb``, the robot's transforms, scene entities and
description from ControllerState, the model graph from TaskModelUpdate. Payloads that do not decode are carried
over as ``{"raw_base64": ...}``.
"""
from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Callable

from mcap.writer import CompressionType, Writer

from bikvil_proto import decode
from bikvil_proto.codec import DecodeError, all_messages
from bikvil_shared.foxglove import RAW_SCHEMA, FoxgloveChannels, Out

from .mcapio import read, recordings


def export(src: str | Path, dst: str | Path, on_message: Callable[[int], None] | None = None) -> int:
    """Write ``dst`` (MCAP, JSON encoding) from the recording(s) at ``src``; returns the message count."""
    by_tag = {c.__struct_config__.tag: c for c in all_messages()}
    conv = FoxgloveChannels()
    n = 0
    with open(dst, "wb") as fh:
        w = Writer(fh, compression=CompressionType.LZ4)
        w.start(profile="", library="bikvil-export-foxglove")
        schemas: dict[str, int] = {}
        channels: dict[tuple[str, str], int] = {}

        def write(o: Out, publish_time: int) -> None:
            if o.name not in schemas:
                schemas[o.name] = w.register_schema(name=o.name, encoding="jsonschema",
                                                    data=json.dumps(o.schema).encode())
            if (o.topic, o.name) not in channels:
                channels[(o.topic, o.name)] = w.register_channel(topic=o.topic, message_encoding="json",
                                                                 schema_id=schemas[o.name])
            w.add_message(channels[(o.topic, o.name)], log_time=o.time_ns, publish_time=publish_time, data=o.data)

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
                    outs = [Out(rec.key, "bikvil.raw", RAW_SCHEMA,
                                json.dumps({"raw_base64": base64.b64encode(rec.data).decode()}).encode(), rec.log_time)]
                else:
                    outs = conv.convert(rec.key, msg, rec.log_time)
                for o in outs:
                    write(o, rec.publish_time if o.time_ns == rec.log_time else o.time_ns)
                    n += 1
                if on_message:
                    on_message(n)
        w.finish()
    return n
