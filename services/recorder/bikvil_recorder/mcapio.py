"""MCAP files of bus traffic: a rotating writer and a reader (pure file I/O, no bus).

Each Zenoh key becomes a channel (``message_encoding = "msgpack"``); each message type a schema
(``encoding = "jsonschema"``, the JSON Schema of its proto definition). A file is written as
``<name>.mcap.active`` and renamed to ``<name>.mcap`` when complete, so a reader never sees a
torn file. Chunks are LZ4-compressed.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import msgspec
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from bikvil_proto.codec import all_messages

UNKNOWN_SCHEMA = "bikvil.unknown"


class _Tag(msgspec.Struct):
    type: str = UNKNOWN_SCHEMA


_tag_decoder = msgspec.msgpack.Decoder(_Tag)


def message_type(payload: bytes) -> str:
    """The ``type`` tag of a msgpack payload, or ``bikvil.unknown`` if it has none or is not msgpack."""
    try:
        return _tag_decoder.decode(payload).type
    except (msgspec.DecodeError, msgspec.ValidationError):
        return UNKNOWN_SCHEMA


def schema_for(tag: str) -> bytes:
    """JSON Schema text of the message with this tag (empty object schema for unknown payloads)."""
    for cls in all_messages():
        if cls.__struct_config__.tag == tag:
            return json.dumps(msgspec.json.schema(cls)).encode()
    return b"{}"


@dataclass
class RotationSettings:
    """When the recorder starts a new file."""

    max_bytes: int = 512 * 1024 * 1024   #: rotate when the current file exceeds this size
    max_age_s: float = 3600.0            #: rotate when the current file is older than this
    chunk_size: int = 1024 * 1024        #: MCAP chunk size before LZ4 compression


@dataclass
class Record:
    """One recorded message: channel key, message type, payload, times in ns since the epoch."""

    key: str
    type: str
    data: bytes
    log_time: int
    publish_time: int
    sequence: int = 0


class RotatingWriter:
    """Writes records into ``directory/<prefix>-<UTC time>-<n>.mcap``, rotating by size and age."""

    def __init__(self, directory: str | Path, prefix: str = "bikvil", settings: RotationSettings | None = None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self.settings = settings or RotationSettings()
        self.completed: list[Path] = []
        self._n = 0
        self._open_file()

    def _open_file(self) -> None:
        self._n += 1
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        self.path = self.dir / f"{self.prefix}-{stamp}-{os.getpid()}-{self._n:04d}.mcap"
        self.active = self.path.with_name(self.path.name + ".active")
        self._fh = open(self.active, "wb")
        self._w = Writer(self._fh, chunk_size=self.settings.chunk_size, compression=CompressionType.LZ4)
        self._w.start(profile="", library="bikvil-recorder")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._opened = time.time()
        self._seq = 0

    def _channel(self, key: str, tag: str) -> int:
        cid = self._channels.get((key, tag))
        if cid is None:
            sid = self._schemas.get(tag)
            if sid is None:
                sid = self._w.register_schema(name=tag, encoding="jsonschema", data=schema_for(tag))
                self._schemas[tag] = sid
            cid = self._w.register_channel(topic=key, message_encoding="msgpack", schema_id=sid,
                                           metadata={"type": tag})
            self._channels[(key, tag)] = cid
        return cid

    def write(self, rec: Record) -> None:
        if (self._fh.tell() > self.settings.max_bytes or time.time() - self._opened > self.settings.max_age_s):
            self.rotate()
        self._seq += 1
        self._w.add_message(self._channel(rec.key, rec.type), log_time=rec.log_time, data=rec.data,
                            publish_time=rec.publish_time, sequence=rec.sequence or self._seq)

    def _finish(self) -> Path:
        self._w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        os.replace(self.active, self.path)
        self.completed.append(self.path)
        return self.path

    def rotate(self) -> Path:
        done = self._finish()
        self._open_file()
        return done

    def close(self) -> Path:
        return self._finish()


def read(path: str | Path) -> Iterator[Record]:
    """Every message of an MCAP file in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            yield Record(key=channel.topic, type=schema.name if schema else UNKNOWN_SCHEMA, data=msg.data,
                         log_time=msg.log_time, publish_time=msg.publish_time, sequence=msg.sequence)


def recordings(path: str | Path) -> list[Path]:
    """A file, or every complete ``*.mcap`` in a directory (``.active`` files are skipped), oldest first."""
    p = Path(path)
    if p.is_dir():
        return sorted(p.glob("*.mcap"))
    if not p.exists():
        raise FileNotFoundError(f"no recording at {p}")
    return [p]
