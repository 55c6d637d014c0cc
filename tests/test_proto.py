"""Every message: round trip, validation errors that name the field, committed schemas up to date."""
import re
import types
import typing

import msgspec
import numpy as np
import pytest

from bikvil_proto import NDArray, DecodeError, all_messages, decode, encode
from bikvil_proto.model import VMP
from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_proto.schemas import drift


def example(t):
    """An example value of type ``t`` (every field filled, nested structs too, within its Meta constraints)."""
    origin = typing.get_origin(t)
    args = typing.get_args(t)
    if origin is typing.Annotated:
        base, metas = args[0], [m for m in args[1:] if isinstance(m, msgspec.Meta)]
        v = example(base)
        for m in metas:
            if m.pattern is not None and not re.search(m.pattern, v):
                v = ""
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                lo = m.ge if m.ge is not None else m.gt
                if m.le is not None and v > m.le:
                    v = type(v)(m.le)
                if lo is not None and v <= lo:
                    v = type(v)(lo + (1 if m.gt is not None else 0))
            if m.min_length is not None and isinstance(v, list):
                v = (v * m.min_length)[:max(m.min_length, len(v))] if v else v
        return v
    if t in SPECIAL:
        return SPECIAL[t]()
    if t is NDArray:
        return NDArray.from_numpy(np.arange(6, dtype=np.float32).reshape(2, 3))
    if isinstance(t, type) and issubclass(t, msgspec.Struct):
        hints = typing.get_type_hints(t, include_extras=True)
        return t(**{f: example(hints[f]) for f in t.__struct_fields__})
    if origin is typing.Literal:
        return args[0]
    if origin in (typing.Union, types.UnionType):
        return example(next(a for a in args if a is not type(None)))
    if origin in (list, typing.List):
        return [example(args[0])] if args else []
    if origin in (dict, typing.Dict):
        return {example(args[0]) if typing.get_origin(args[0]) is typing.Literal else "k": example(args[1])} \
            if args else {}
    if origin is tuple:
        return tuple(example(a) for a in args)
    if t is typing.Any:
        return "any"
    return {str: "x", int: 3, float: 1.5, bool: True, bytes: b"\x00\x01", list: [1.0, 2.0], dict: {"a": 1}}[t]


#: structs whose fields must fit together (checked by their __post_init__)
SPECIAL = {
    VMP: lambda: VMP(centres=[1.0, 0.5, 0.0], width=0.2, weights=NDArray.from_numpy(np.zeros((3, 2))),
                     start=[0.0, 1.0], goal=[1.0, 0.0], duration=2.0, via_points=[[0.5, 0.4, 0.6]]),
    FrameBatch: lambda: FrameBatch(task="t", demo="d", first=0, total=2, fps=15.0,
                                   camera=CameraInfo(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5),
                                   objects=["cup"], rgb=[b"png"], depth=[b"png"], masks=[b"png"],
                                   categories={"cup": "cup"}, hands=["left_hand"]),
}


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
    field = next((f for f in cls.__struct_fields__ if f != "header"), "header")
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


# -- what decoding refuses (the checks are in proto/, not in each service) ------------------------------------
def _constraint(**geometry):
    return {"priority": 0, "keypoint": 1, "frame": 0, "geometry": geometry}


@pytest.mark.parametrize("geometry,says", [
    ({"type": "p2p", "target": [0.0, float("nan"), 0.0]}, "target"),
    ({"type": "p2p", "target": [0.0, float("inf"), 0.0]}, "target"),
    ({"type": "p2p", "target": [0.0, 0.0]}, "length >= 3"),
    ({"type": "p2l", "point": [0, 0, 0], "direction": [0, 0, 0]}, "zero length"),
    ({"type": "p2P", "point": [0, 0, 0], "normal": [0.0, -float("inf"), 1.0]}, "normal"),
    ({"type": "p2c", "curve": [[0, 0, 0]]}, "length >= 2"),
    ({"type": "p2S", "surface": [[0, 0, 0]] * 5, "grid": [2, 2]}, "needs 4 surface points"),
    ({"type": "pose", "position": [0, 0, 0], "rotation": [2, 0, 0, 0, 1, 0, 0, 0, 1]}, "not orthonormal"),
    ({"type": "pose", "position": [0, 0, 0], "rotation": [-1, 0, 0, 0, 1, 0, 0, 0, 1]}, "reflection"),
    ({"type": "p2x", "target": [0, 0, 0]}, "Invalid value 'p2x'"),
])
def test_constraint_geometry_refused(geometry, says):
    from bikvil_proto.model import Constraint
    with pytest.raises(msgspec.ValidationError, match=says):
        msgspec.msgpack.decode(msgspec.msgpack.encode(_constraint(**geometry)), type=Constraint)


def test_every_constraint_type_round_trips():
    from bikvil_proto.model import GEOMETRY, Constraint, make_geometry
    fields = {"p2p": {"target": [0, 0, 0.1]}, "p2l": {"point": [0, 0, 0], "direction": [1, 0, 0]},
              "p2P": {"point": [0, 0, 0], "normal": [0, 0, 1]}, "p2c": {"curve": [[0, 0, 0], [0.1, 0, 0]]},
              "p2S": {"surface": [[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]], "grid": [2, 2]},
              "pose": {"position": [0, 0, 0], "rotation": [0, -1, 0, 1, 0, 0, 0, 0, 1]}}
    assert set(fields) == set(GEOMETRY)
    for t, f in fields.items():
        c = Constraint(priority=0, keypoint=2, frame=0, geometry=make_geometry(t, f))
        back = msgspec.msgpack.decode(msgspec.msgpack.encode(c), type=Constraint)
        assert back == c and back.type == t
    with pytest.raises(ValueError, match="unknown constraint type"):
        make_geometry("p2q", {})
    with pytest.raises(ValueError, match="p2p geometry"):
        make_geometry("p2p", {"target": [float("nan")] * 3})


def test_messages_refuse_bad_stages_names_numbers():
    from bikvil_proto.demo import DemoStatus
    ok = {"type": "demo.status.v2", "task": "t", "demo": "d", "stage": "failed", "service": "tracking"}
    assert decode(msgspec.msgpack.encode(ok), DemoStatus).stage == "failed"
    for bad, says in (({"stage": "lost"}, "stage"), ({"task": "a/b"}, "task"), ({"sha256": "xyz"}, "sha256"),
                      ({"stages_done": ["learned"]}, "stages_done")):
        with pytest.raises(DecodeError, match=says):
            decode(msgspec.msgpack.encode({**ok, **bad}), DemoStatus)
    prog = {"type": "progress.v2", "job": "d", "stage": "flow", "done": 1.0, "total": 2.0}
    from bikvil_proto import Progress
    assert decode(msgspec.msgpack.encode(prog), Progress).stage == "flow"
    for bad in ({"stage": "failed"}, {"done": float("nan")}, {"job": "a/b"}):
        with pytest.raises(DecodeError):
            decode(msgspec.msgpack.encode({**prog, **bad}), Progress)


def test_frame_batch_counts_and_camera_refused():
    good = msgspec.msgpack.decode(encode(SPECIAL[FrameBatch]()))
    assert decode(msgspec.msgpack.encode(good), FrameBatch).total == 2
    for bad, says in (({"depth": []}, "1 rgb images but 0 depth"), ({"first": 2}, "beyond total"),
                      ({"fps": 0.0}, "fps"), ({"rgb_encoding": "gif"}, "rgb_encoding"),
                      ({"camera": {**good["camera"], "fx": -1.0}}, "fx"),
                      ({"camera": {**good["camera"], "width": 0}}, "width")):
        with pytest.raises(DecodeError, match=says):
            decode(msgspec.msgpack.encode({**good, **bad}), FrameBatch)


def test_vmp_fields_must_fit():
    good = msgspec.to_builtins(SPECIAL[VMP]())
    assert msgspec.convert(good, VMP).via_points == [[0.5, 0.4, 0.6]]
    for bad, says in (({"start": [0.0]}, "start has 1"), ({"via_points": [[1.0, 0.0, 0.0]]}, "0 < s < 1"),
                      ({"via_points": [[0.5, 0.0]]}, r"\[s, y_1..y_2\]"), ({"width": 0.0}, "width"),
                      ({"centres": [1.0]}, r"weights must be float \(1, 2\)")):
        with pytest.raises(msgspec.ValidationError, match=says):
            msgspec.convert({**good, **bad}, VMP)
