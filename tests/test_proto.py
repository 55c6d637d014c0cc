"""Every message: round trip, validation errors that name the field, committed schemas up to date."""
import typing

import msgspec
import numpy as np
import pytest

from bikvil_proto import NDArray, DecodeError, all_messages, decode, encode
from bikvil_proto.schemas import drift


def example(t):
    """An example value of type ``t`` (every field filled, nested structs too)."""
    origin = typing.get_origin(t)
    args = typing.get_args(t)
    if t is NDArray:
        return NDArray.from_numpy(np.arange(6, dtype=np.float32).reshape(2, 3))
    if isinstance(t, type) and issubclass(t, msgspec.Struct):
        hints = typing.get_type_hints(t)
        return t(**{f: example(hints[f]) for f in t.__struct_fields__})
    if origin is typing.Literal:
        return args[0]
    if origin is typing.Union:
        return example(next(a for a in args if a is not type(None)))
    if origin in (list, typing.List):
        return [example(args[0])] if args else []
    if origin in (dict, typing.Dict):
        return {"k": example(args[1])} if args else {}
    if origin is tuple:
        return tuple(example(a) for a in args)
    if t is typing.Any:
        return "any"
    return {str: "x", int: 3, float: 1.5, bool: True, bytes: b"\x00\x01", list: [1.0, 2.0], dict: {"a": 1}}[t]


MESSAGES = all_messages()


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.__struct_config__.tag)
def test_round_trip(cls):
    msg = example(cls)
    data = encode(msg)
    assert decode(data, cls) == msg
    assert decode(data) == msg          # as part of the tagged union of all messages


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.__struct_config__.tag)
def test_wrong_type_names_the_field(cls):
    raw = msgspec.to_builtins(example(cls))
    field = next(f for f in cls.__struct_fields__ if f != "header")
    raw[field] = {"not": "right"} if not isinstance(raw[field], dict) else 12345
    with pytest.raises(DecodeError) as e:
        decode(msgspec.msgpack.encode(raw), cls)
    assert f"$.{field}" in str(e.value)


def test_corrupted_payload_rejected():
    cls = MESSAGES[0]
    data = encode(example(cls))
    for bad in (data[: len(data) // 2], b"", b"\xc1", b"\x93\x01\x02"):
        with pytest.raises(DecodeError):
            decode(bad, cls)


def test_ndarray_validates():
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    nd = NDArray.from_numpy(a)
    assert np.array_equal(nd.to_numpy(), a)
    with pytest.raises(ValueError, match="needs 48"):
        NDArray(dtype="<f4", shape=[3, 4], data=b"\0" * 10).to_numpy()
    with pytest.raises(ValueError, match="not allowed"):
        NDArray(dtype="O", shape=[1], data=b"\0").to_numpy()


def test_committed_schemas_match_definitions():
    assert drift() == [], "run `make schemas` and commit proto/bikvil_proto/schemas/"
