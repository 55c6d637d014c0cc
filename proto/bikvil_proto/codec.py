"""msgpack encoding and validating decoding of bus messages.

Every message class registers itself in :data:`REGISTRY` through its module being
listed in :data:`MODULES`; :func:`decode` accepts any registered message (tagged union)
or a given type, and raises :class:`DecodeError` naming the offending field.
"""
from __future__ import annotations

import importlib
from typing import Any, TypeVar

import msgspec

from .common import Message

T = TypeVar("T")

#: modules of proto/ that define messages; each new module is added here
MODULES = ["common", "demo", "perception", "model", "controller"]


class DecodeError(ValueError):
    """A payload that is not a valid message; ``str()`` names the field and the problem."""


def _load_modules() -> None:
    for m in MODULES:
        try:
            importlib.import_module(f"bikvil_proto.{m}")
        except ModuleNotFoundError as e:  # a module not written yet
            if e.name != f"bikvil_proto.{m}":
                raise


def all_messages() -> list[type]:
    """Every concrete message class (subclasses of Message with a tag), sorted by tag."""
    _load_modules()
    out, todo = [], list(Message.__subclasses__())
    while todo:
        c = todo.pop()
        todo.extend(c.__subclasses__())
        if c.__struct_config__.tag is not None:
            out.append(c)
    return sorted(out, key=lambda c: c.__struct_config__.tag)


_encoder = msgspec.msgpack.Encoder()
_decoders: dict[Any, msgspec.msgpack.Decoder] = {}


def encode(msg: Any) -> bytes:
    """Encode a message to msgpack bytes."""
    return _encoder.encode(msg)


def decode(data: bytes | bytearray | memoryview, type: type[T] | None = None) -> T:
    """Decode and validate ``data`` as ``type`` (default: any registered message)."""
    key = type
    dec = _decoders.get(key)
    if dec is None:
        if type is None:
            msgs = all_messages()
            dec = msgspec.msgpack.Decoder(msgs[0] if len(msgs) == 1 else __import__("typing").Union[tuple(msgs)])
        else:
            dec = msgspec.msgpack.Decoder(type)
        _decoders[key] = dec
    try:
        return dec.decode(bytes(data))
    except msgspec.ValidationError as e:
        raise DecodeError(f"invalid message: {e}") from None
    except msgspec.DecodeError as e:
        raise DecodeError(f"malformed msgpack: {e}") from None
