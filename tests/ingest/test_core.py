"""Pure parts of ingest: settings, archive checks, downsampling plan, frame encoding, assembly, the store."""
from __future__ import annotations

import io
import json
import zipfile

import cv2
import numpy as np
import pytest

from bikvil_ingest import frames, pipeline
from bikvil_ingest.errors import IngestError
from bikvil_ingest.settings import IngestSettings
from bikvil_ingest.store import DemoRecord, DemoStore
from bikvil_ingest.validate import check_archive, check_upload
from bikvil_proto import NDArray
from bikvil_proto.perception import CameraInfo, HandTracks, ObjectTracks
from bikvil_shared import trajectory


def test_settings_from_env(tmp_path):
    s = IngestSettings.from_env({"BIKVIL_DATA_DIR": str(tmp_path), "BIKVIL_INGEST_PORT": "9000",
                                 "BIKVIL_INGEST_MAX_UPLOAD_MB": "1.5", "BIKVIL_INGEST_FRAME_STEP": "2"})
    assert s.port == 9000 and s.max_upload_bytes == int(1.5 * (1 << 20)) and s.frame_step == 2
    assert s.store_dir == tmp_path / "ingest"
    with pytest.raises(ValueError, match="BIKVIL_INGEST_PORT='x'"):
        IngestSettings.from_env({"BIKVIL_INGEST_PORT": "x"})
    with pytest.raises(ValueError, match="rgb_encoding must be png or jpeg"):
        IngestSettings.from_env({"BIKVIL_INGEST_RGB_ENCODING": "gif"})
    with pytest.raises(ValueError, match="frame_step must be positive"):
        IngestSettings.from_env({"BIKVIL_INGEST_FRAME_STEP": "0"})


def _zip(members: dict[str, bytes], symlink: str | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in members.items():
            z.writestr(k, v)
        if symlink:
            info = zipfile.ZipInfo(symlink)
            info.external_attr = (0o120777 << 16)
            z.writestr(info, "/etc/passwd")
    return buf.getvalue()


@pytest.mark.parametrize("members,symlink,code,status", [
    ({"a/../../x": b"1"}, None, "unsafe_path", 400),
    ({"C:/x": b"1"}, None, "unsafe_path", 400),
    ({"a\\..\\x": b"1"}, None, "unsafe_path", 400),
    ({"ok.txt": b"1"}, "link", "unsafe_path", 400),
    ({f"m{i}": b"" for i in range(30)}, None, "too_many_members", 400),
    ({"big": bytes(3 << 20)}, None, "decompression_bomb", 413),
])
def test_archive_checks(members, symlink, code, status):
    s = IngestSettings(max_members=20, max_unpacked_bytes=10 << 20, max_member_ratio=100)
    with pytest.raises(IngestError) as e:
        check_archive(_zip(members, symlink), "u.zip", s)
    assert e.value.code == code and e.value.status == status and e.value.message.startswith("u.zip")


def test_total_unpacked_limit_and_crc():
    s = IngestSettings(max_unpacked_bytes=1000, max_member_ratio=1e9)
    with pytest.raises(IngestError, match="unpack to more than 1000"):
        check_archive(_zip({"a": bytes(600), "b": bytes(600)}), "u.zip", s)
    data = bytearray(_zip({"a.txt": b"hello world" * 100}))
    i = data.find(b"PK\x01\x02")  # corrupt the compressed stream before the central directory
    data[i - 20:i - 10] = b"\xff" * 10
    with pytest.raises(IngestError) as e:
        check_archive(bytes(data), "u.zip", IngestSettings())
    assert e.value.code == "bad_archive"


def test_upload_kinds(make_bundle, make_traj):
    s = IngestSettings()
    c = check_upload("pour", "x.zip", make_bundle(n=3), s)
    assert c.kind == "bundle" and c.n_frames == 3 and c.objects == ["cup"] and c.has_hand_keypoints
    c = check_upload("pour", "whatever.bin", make_traj(), s)  # an npz is recognised by its members
    assert c.kind == "trajectory" and c.name == "t0"
    with pytest.raises(IngestError, match="form field 'task'"):
        check_upload("", "x.zip", make_bundle(), s)


def test_plan_and_intrinsics():
    cam = CameraInfo(width=640, height=480, fx=600, fy=600, cx=319.5, cy=239.5)
    p = frames.plan(1000, 30.0, cam, frame_step=2, max_frames=300, max_width=320)
    assert p.step == 4 and len(p.indices) == 250 and p.indices[:3] == [0, 4, 8] and p.fps == 7.5
    assert (p.camera.width, p.camera.height, p.camera.fx, p.camera.cx, p.camera.cy) == (320, 240, 300, 159.5, 119.5)
    p = frames.plan(10, 30.0, cam, 1, 300, 1280)
    assert p.step == 1 and p.camera == CameraInfo(width=640, height=480, fx=600, fy=600, cx=319.5, cy=239.5)


def test_frame_encoding_and_batches():
    cam = CameraInfo(width=64, height=48, fx=60, fy=60, cx=31.5, cy=23.5)
    p = frames.plan(5, 10.0, cam, 1, 300, 32)
    depth = np.full((48, 64), 0.8, np.float32)
    depth[0, 0] = np.nan
    mask = np.zeros((48, 64), np.uint8)
    mask[10:20, 10:20] = 1
    fr = [(i, np.full((48, 64, 3), i * 10, np.uint8), depth, mask) for i in range(5)]
    out = list(frames.batches("t", "d", p, fr, ["cup"], {"cup": "cup"}, ["left_hand"], batch_frames=2))
    assert [b.first for b in out] == [0, 2, 4] and [len(b.rgb) for b in out] == [2, 2, 1]
    d = cv2.imdecode(np.frombuffer(out[0].depth[0], np.uint8), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.uint16 and d.shape == (24, 32) and d[0, 0] == 0 and d[12, 12] == 800
    rgb = cv2.imdecode(np.frombuffer(out[2].rgb[0], np.uint8), cv2.IMREAD_COLOR)
    assert rgb.shape == (24, 32, 3) and int(rgb[0, 0, 0]) == 40
    jp = list(frames.batches("t", "d", p, fr, ["cup"], {}, [], 8, rgb_encoding="jpeg"))
    assert jp[0].rgb_encoding == "jpeg" and jp[0].rgb[0][:2] == b"\xff\xd8"
    with pytest.raises(ValueError, match="gave 2 of the 5"):
        list(frames.batches("t", "d", p, fr[:2], ["cup"], {}, [], 2))


def _nd(a):
    return NDArray.from_numpy(np.asarray(a))


def test_assemble_resamples_hands_fills_gaps_and_rejects_untracked():
    T = 6
    t = np.arange(T) / 5.0
    pts = np.random.default_rng(0).normal(0, 0.1, (T, 4, 3)).astype(np.float32)
    objs = ObjectTracks(task="t", demo="d", time=_nd(t), points={"cup": _nd(pts)}, canonical={"cup": _nd(pts[0])})
    hand = np.arange(3 * 21 * 3, dtype=np.float32).reshape(3, 21, 3) / 1000
    hands = HandTracks(task="t", demo="d", time=_nd(t[::2]), hands={"left_hand": _nd(hand),
                                                                   "right_hand": _nd(np.full((3, 21, 3), np.nan))})
    d = pipeline.assemble("t", "d", objs, hands, {"cup": "mug", "gone": "x"})
    assert d.hands["left_hand"].shape == (T, 21, 3) and "right_hand" not in d.hands  # never seen: left out
    np.testing.assert_allclose(d.hands["left_hand"][1], hand[0])  # t=0.2 nearest to 0.0 (tie → earlier)
    np.testing.assert_allclose(d.hands["left_hand"][3], hand[1])
    assert d.categories == {"cup": "mug"}
    gap = pts.copy()
    gap[2, 1] = np.nan                                   # a point lost for one step is interpolated
    objs.points["cup"] = _nd(gap)
    filled = pipeline.assemble("t", "d", objs, hands).points["cup"]
    np.testing.assert_allclose(filled[2, 1], (pts[1, 1] + pts[3, 1]) / 2, atol=1e-6)
    objs.points["cup"] = _nd(np.full_like(pts, np.nan))  # an object never tracked is refused, naming it
    with pytest.raises(trajectory.TrajectoryError, match="points/cup"):
        pipeline.assemble("t", "d", objs, hands)
    objs.points["cup"] = _nd(pts)                        # hands are checked as tracking checks them
    for bad, why in ((np.zeros((3, 20, 3), np.float32), r"hands/left_hand: shape \(3, 20, 3\), expected \(3, 21, 3\)"),
                     (np.full((3, 21, 3), np.inf, np.float32), "hands/left_hand: infinite keypoints")):
        wrong = HandTracks(task="t", demo="d", time=_nd(t[::2]), hands={"left_hand": _nd(bad)})
        with pytest.raises(trajectory.TrajectoryError, match="demo t/d: HandTracks of t/d: " + why):
            pipeline.assemble("t", "d", objs, wrong)


def test_waiting_stage_and_pass_through():
    assert pipeline.waiting_stage([]) == "tracking"
    assert pipeline.waiting_stage(["tracking"]) == "handpose"
    assert pipeline.waiting_stage(["handpose", "tracking"]) is None
    kp = np.random.default_rng(0).normal(size=(10, 21, 3)).astype(np.float32)
    ht = pipeline.hand_tracks_from_keypoints("t", "d", {"left_hand": kp}, np.array([0, 5]), 10.0)
    assert ht.time.to_numpy().tolist() == [0.0, 0.5]
    np.testing.assert_array_equal(ht.hands["left_hand"].to_numpy()[1], kp[5])


def test_store_survives_restart_and_broken_index(tmp_path):
    st = DemoStore(tmp_path)
    rec = DemoRecord(id="abc", task="t", sha256="abc" + "0" * 61, kind="bundle", filename="x.zip", size=3)
    st.add(rec, b"xyz")
    st.update("abc", stage="tracking", done="handpose", message="m")
    st.put_result("abc", "objects.msgpack", b"\x01")
    st2 = DemoStore(tmp_path)
    r = st2.get("abc")
    assert r.stage == "tracking" and r.stages_done == ["handpose"] and st2.blob(r) == b"xyz"
    assert st2.get_result("abc", "objects.msgpack") == b"\x01"
    assert not list(tmp_path.rglob("*.tmp"))  # no temporary files left behind
    (tmp_path / "index.json").write_text("{not json")
    st3 = DemoStore(tmp_path)
    assert st3.demos == {} and "unreadable" in st3.load_problems[0]
    assert list(tmp_path.glob("index.broken-*.json"))  # kept aside, not lost
    with pytest.raises(ValueError, match="unknown stage"):
        st2.update("abc", stage="nowhere")


def test_index_entry_without_blob_is_reported(tmp_path):
    st = DemoStore(tmp_path)
    rec = DemoRecord(id="abc", task="t", sha256="abc" + "0" * 61, kind="bundle", filename="x.zip", size=3)
    st.add(rec, b"xyz")
    st.blob_path(rec).unlink()
    st2 = DemoStore(tmp_path)
    assert "abc" not in st2.demos and "blob" in st2.load_problems[0]
    assert json.loads((tmp_path / "index.json").read_text())["demos"]["abc"]  # the index entry is kept
