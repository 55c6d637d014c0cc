"""Building blocks shared by every message: arrays, headers, errors, constrained number and name types.

Arrays travel as :class:`NDArray` (dtype string, shape, raw little-endian bytes),
which is compact in msgpack (a `bin` field) and exact (no float-to-text round trip).

Constrained types (msgspec ``Meta``) make decoding refuse what would otherwise be checked by hand: a bound
``ge``/``le`` refuses ±inf, and NaN fails every comparison, so :data:`Finite` refuses NaN and ±inf.
"""
from __future__ import annotations

import time
from typing import Annotated, Any

import msgspec

# numpy is imported where arrays are converted, so a process that only routes messages (the router) needs none

SCHEMA_VERSION = 2

#: bound of every finite number on the wire (also refuses NaN and ±inf)
BIG = 1e12
Finite = Annotated[float, msgspec.Meta(ge=-BIG, le=BIG, description="a finite number")]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0, le=BIG)]
Positive = Annotated[float, msgspec.Meta(gt=0.0, le=BIG)]
Count = Annotated[int, msgspec.Meta(ge=0, le=2**31)]
Vec3 = Annotated[list[Finite], msgspec.Meta(min_length=3, max_length=3, description="x, y, z")]
#: a task, demo, robot, service or object name (the names inside key expressions)
Name = Annotated[str, msgspec.Meta(pattern=r"^[A-Za-z0-9_.\-]{1,128}$", description="1-128 of [A-Za-z0-9_.-]")]

#: dtypes allowed on the wire (little-endian, numpy ``dtype.str``)
ALLOWED_DTYPES = ("<f4", "<f8", "<i4", "<i8", "|u1", "<u2", "<u4", "|b1", "|i1", "<i2")


class Message(msgspec.Struct, kw_only=True, tag_field="type", forbid_unknown_fields=False):
    """Base of every bus message; ``type`` (the tag) names the message and its version."""


class NDArray(msgspec.Struct, frozen=True, tag="ndarray.v1"):
    """An n-dimensional array: ``dtype`` (numpy dtype string, e.g. ``<f4``), ``shape``, C-order ``data``."""

    dtype: str
    shape: list[int]
    data: bytes

    @classmethod
    def from_numpy(cls, a: Any) -> "NDArray":
        import numpy as np

        a = np.ascontiguousarray(a)
        if a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        dt = a.dtype.str
        if dt not in ALLOWED_DTYPES:
            raise ValueError(f"dtype {dt} is not allowed on the wire (allowed: {', '.join(ALLOWED_DTYPES)})")
        return cls(dtype=dt, shape=list(a.shape), data=a.tobytes())

    def to_numpy(self) -> np.ndarray:
        """Decode and validate: dtype allowed, size of ``data`` matches ``shape``."""
        import numpy as np

        if self.dtype not in ALLOWED_DTYPES:
            raise ValueError(f"dtype {self.dtype!r} is not allowed")
        if any(d < 0 for d in self.shape):
            raise ValueError(f"negative dimension in shape {self.shape}")
        dt = np.dtype(self.dtype)
        n = int(np.prod(self.shape, dtype=np.int64)) if self.shape else 1
        if n * dt.itemsize != len(self.data):
            raise ValueError(
                f"data holds {len(self.data)} bytes but shape {self.shape} of {self.dtype} needs {n * dt.itemsize}")
        return np.frombuffer(self.data, dtype=dt).reshape(self.shape).copy()


class Header(msgspec.Struct, kw_only=True):
    """Who sent a message and when: ``stamp`` is UNIX time in seconds, ``source`` the service instance."""

    stamp: float = msgspec.field(default_factory=time.time)
    source: str = ""
    seq: int = 0


class ErrorReply(Message, tag="error.v1"):
    """A refusal: ``code`` (machine-readable), ``message`` (says what is wrong and where)."""

    code: str
    message: str
    header: Header = msgspec.field(default_factory=Header)


class Ack(Message, tag="ack.v1"):
    """An acknowledgement of a request; ``detail`` holds request-specific fields."""

    ok: bool = True
    message: str = ""
    detail: dict[str, Any] = {}
    header: Header = msgspec.field(default_factory=Header)


class Progress(Message, tag="progress.v2"):
    """Progress of a long job: ``done`` of ``total`` units, ``stage`` names the step (never ``failed``: a failure
    travels only as a :class:`~bikvil_proto.demo.DemoStatus`)."""

    job: Name
    stage: Annotated[str, msgspec.Meta(pattern=r"^(?!failed$)[a-z0-9_]{1,32}$")]
    done: Finite
    total: Finite
    message: str = ""
    header: Header = msgspec.field(default_factory=Header)


class ServiceStatus(Message, tag="service.status.v1"):
    """One service instance's counters and stage latencies (reply on ``bikvil/status/<service>/<instance>``).

    ``counts``: e.g. ``rejected`` (bad bus payloads), ``retries``, ``failures`` and per-stage variants
    (``retries.learner``). ``latency_s``: per stage, ``{"count", "sum", "max"}`` in seconds (monotonic clock)."""

    service: Name
    instance: Name
    uptime_s: NonNegative = 0.0
    counts: dict[str, Count] = {}
    latency_s: dict[str, dict[str, NonNegative]] = {}
    header: Header = msgspec.field(default_factory=Header)
