"""MCAP files of bus traffic: a rotating writer and a reader (pure file I/O, no bus).

Each Zenoh key becomes a channel (``message_encoding = "msgpack"``); each message type a schema
(``encoding = "jsonschema"``, the JSON Schema of its proto definition). Chunks are LZ4-compressed.

A file is written as ``<name>.mcap.active`` and renamed to ``<name>.mcap`` when complete (footer and
summary written). While it is active it is readable up to its last complete chunk: the writer finishes
the current chunk at least every ``flush_s`` seconds (and when it reaches ``chunk_size``) and flushes it
to the file, and :func:`read` reads an ``.active`` file sequentially, record by record, stopping before a
record that is not completely written yet. So a reader is at most ``flush_s`` behind the bus, nothing is
copied twice, and files keep the size the user chose (the alternative, closing files every few seconds,
would make thousands of small files a day).
"""
from __future__ import annotations

import io
import json
import os
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import msgspec
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from bikvil_proto.codec import all_messages

from .retention import RetentionSettings, enforce

UNKNOWN_SCHEMA = "bikvil.unknown"
ACTIVE_SUFFIX = ".active"
MAGIC = b"\x89MCAP0\r\n"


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
    """When the recorder starts a new file, and how often it makes the current one readable."""

    max_bytes: int = 512 * 1024 * 1024   #: rotate when the current file exceeds this size
    max_age_s: float = 3600.0            #: rotate when the current file is older than this (s)
    chunk_size: int = 1024 * 1024        #: MCAP chunk size before LZ4 compression
    #: finish and flush the current chunk at least this often (s): readers of the active file are at most this far
    #: behind; each chunk costs ~100 B of index, so 2 s adds < 0.2 MB/h
    flush_s: float = 2.0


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

    def __init__(self, directory: str | Path, prefix: str = "bikvil", settings: RotationSettings | None = None,
                 retention: RetentionSettings | None = None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self.settings = settings or RotationSettings()
        self.retention = retention            #: None: keep everything
        self.completed: list[Path] = []
        self._n = 0
        self._open_file()
        self._retain()

    def _open_file(self) -> None:
        self._n += 1
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        self.path = self.dir / f"{self.prefix}-{stamp}-{os.getpid()}-{self._n:04d}.mcap"
        self.active = self.path.with_name(self.path.name + ACTIVE_SUFFIX)
        self._fh = open(self.active, "wb")
        self._w = Writer(self._fh, chunk_size=self.settings.chunk_size, compression=CompressionType.LZ4)
        self._w.start(profile="", library="bikvil-recorder")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._opened = time.time()
        self._seq = 0
        self._unflushed = 0                   # messages not yet in a finished chunk
        self._flushed = time.monotonic()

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
        self._unflushed += 1
        self.tick()

    def tick(self) -> None:
        """Periodic work, also when no message comes: flush a chunk that is ``flush_s`` old, rotate a file that is
        ``max_age_s`` old (if it holds messages), apply the retention every ``check_s``."""
        now = time.monotonic()
        if self._unflushed and now - self._flushed >= self.settings.flush_s:
            self.flush()
        if self._seq and time.time() - self._opened > self.settings.max_age_s:
            self.rotate()
        if self.retention is not None and now - self._retained >= self.retention.check_s:
            self._retain()

    def flush(self) -> None:
        """Finish the current chunk and write it to the file: a reader of the active file sees every message."""
        self._w.flush()
        self._unflushed = 0
        self._flushed = time.monotonic()

    def _retain(self) -> None:
        self._retained = time.monotonic()
        if self.retention is not None:
            enforce(self.dir, self.prefix, self.active, self.retention)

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
        self._retain()
        return done

    def close(self) -> Path:
        return self._finish()


def read(path: str | Path) -> Iterator[Record]:
    """Every message of an MCAP file: a complete file in log-time order; an ``.active`` one (being written) in file
    order up to its last complete chunk (if it was completed meanwhile, the complete file is read)."""
    p = Path(path)
    if p.name.endswith(ACTIVE_SUFFIX):
        try:
            f = open(p, "rb")
        except FileNotFoundError:
            done = p.with_name(p.name[:-len(ACTIVE_SUFFIX)])
            if not done.exists():
                raise FileNotFoundError(f"no recording at {p} (nor its completed {done.name})") from None
            yield from read(done)
            return
        with f:
            yield from _read_written(f)
        return
    with open(p, "rb") as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            yield Record(key=channel.topic, type=schema.name if schema else UNKNOWN_SCHEMA, data=msg.data,
                         log_time=msg.log_time, publish_time=msg.publish_time, sequence=msg.sequence)


def complete_prefix(f) -> int:
    """Bytes of ``f`` (an MCAP file being written) that hold whole records: after the magic, each record is
    opcode (1 B), length L (8 B, little-endian), L bytes; the first record that does not fit in the file ends it.
    0 when even the magic is not written yet; ValueError when the file is not MCAP."""
    size = os.fstat(f.fileno()).st_size
    f.seek(0)
    head = f.read(len(MAGIC))
    if len(head) < len(MAGIC):
        return 0
    if head != MAGIC:
        raise ValueError(f"{getattr(f, 'name', 'file')} is not an MCAP file (magic {head!r})")
    pos = len(MAGIC)
    while pos + 9 <= size:
        f.seek(pos)
        _, length = struct.unpack("<BQ", f.read(9))
        if pos + 9 + length > size:
            break
        pos += 9 + length
    f.seek(0)
    return pos


class _Prefix(io.RawIOBase):
    """The first ``n`` bytes of a file, as a stream."""

    def __init__(self, f, n: int):
        self._f, self._left = f, n

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        if self._left <= 0:
            return 0
        data = self._f.read(min(len(b), self._left))
        b[:len(data)] = data
        self._left -= len(data)
        return len(data)


def _read_written(f) -> Iterator[Record]:
    """The messages of the complete records at the start of ``f`` (a file still being written)."""
    n = complete_prefix(f)
    if n == 0:
        return
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    records = StreamReader(io.BufferedReader(_Prefix(f, n))).records
    while True:
        try:
            r = next(records)
        except (StopIteration, EndOfFile):
            return
        if isinstance(r, Schema):
            schemas[r.id] = r.name
        elif isinstance(r, Channel):
            channels[r.id] = (r.topic, r.schema_id)
        elif isinstance(r, Message) and r.channel_id in channels:
            topic, sid = channels[r.channel_id]
            yield Record(key=topic, type=schemas.get(sid, UNKNOWN_SCHEMA), data=r.data, log_time=r.log_time,
                         publish_time=r.publish_time, sequence=r.sequence)


def recordings(path: str | Path) -> list[Path]:
    """A file, or every recording in a directory — complete ``*.mcap`` and ``*.mcap.active`` being written (read up
    to their last complete chunk) — in name order, which is time order (names start with the UTC time)."""
    p = Path(path)
    if p.is_dir():
        return sorted(list(p.glob("*.mcap")) + list(p.glob("*.mcap" + ACTIVE_SUFFIX)), key=lambda f: f.name)
    if not p.exists() and not (p.name.endswith(ACTIVE_SUFFIX) and p.with_name(p.name[:-len(ACTIVE_SUFFIX)]).exists()):
        raise FileNotFoundError(f"no recording at {p}")
    return [p]
