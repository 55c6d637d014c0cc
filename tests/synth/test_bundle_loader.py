"""The demo-bundle loader: round trips, zip handling, and clear errors for malformed input."""
from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from bikvil_shared.bundle import BundleError, BundleLimits, open_bundle
from bikvil_shared.bundle_write import BundleWriter

W, H, T = 32, 24, 5
META = {"task": "pour_water", "demo": "d001", "fps": 30.0, "segment": [1, 4], "hands": ["left_hand"],
        "objects": [{"name": "cup", "category": "cup"}, {"name": "kettle", "category": "kettle"}]}
CAMERA = {"fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5, "width": W, "height": H, "depth_scale": 0.001}


def frames():
    rng = np.random.default_rng(3)
    for t in range(T):
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        depth = np.full((H, W), 0.5 + 0.01 * t, np.float32)
        depth[0, 0] = np.nan
        mask = np.zeros((H, W), np.uint8)
        mask[5:10, 5:10], mask[12:20, 3:8] = 1, 2
        yield rgb, depth, mask


def write(path: Path, fmt="dir", rgb_video=False, depth_video=False, hands=True) -> Path:
    w = BundleWriter(path, META, CAMERA, fmt=fmt, rgb_video=rgb_video, depth_video=depth_video)
    for rgb, depth, mask in frames():
        w.add(rgb, depth, mask)
    return w.close(hands={"left_hand": np.full((T, 21, 3), 0.3)} if hands else None)


@pytest.fixture
def good(tmp_path) -> Path:
    return write(tmp_path / "good")


def zip_dir(d: Path, extra: dict[str, bytes] | None = None, prefix: str = "") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(d.rglob("*")):
            if p.is_file():
                z.write(p, prefix + p.relative_to(d).as_posix())
        for name, data in (extra or {}).items():
            z.writestr(name, data)
    return buf.getvalue()


def png(img) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


# -- round trips ------------------------------------------------------------------------------------------------
def test_png_dir_round_trip_is_exact(good):
    with open_bundle(good) as b:
        assert (b.n_frames, b.meta.segment, b.meta.task, b.meta.demo) == (T, (1, 4), "pour_water", "d001")
        assert b.meta.categories == {"cup": "cup", "kettle": "kettle"}
        assert b.hands["left_hand"].shape == (T, 21, 3)
        for (i, rgb, depth, mask), (rgb0, depth0, mask0) in zip(b.frames(), frames()):
            assert np.array_equal(rgb, rgb0) and np.array_equal(mask, mask0)
            assert np.isnan(depth[0, 0]) and np.allclose(depth[1:], depth0[1:], atol=5e-4)
        assert [i for i, *_ in b.frames(*b.meta.segment)] == [1, 2, 3]
        assert [i for i, *_ in b.frames(0, 5, 2)] == [0, 2, 4]


def test_zip_with_top_folder_and_video_streams(tmp_path):
    d = write(tmp_path / "vid", rgb_video=True, depth_video=True)
    data = zip_dir(d, prefix="my_demo/")
    with open_bundle(data) as b:
        assert b.n_frames == T
        for (i, rgb, depth, mask), (rgb0, depth0, _m) in zip(b.frames(), frames()):
            assert np.allclose(depth[1:], depth0[1:], atol=5e-4)  # FFV1 gray16 is lossless
            assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8


def test_zip_file_path_written_by_writer(tmp_path):
    p = write(tmp_path / "z", fmt="zip")
    assert p.suffix == ".zip"
    with open_bundle(p) as b:
        assert len(list(b.frames())) == T


# -- malformed input: every error names the file and the problem ------------------------------------------------
def expect(source, *words, limits=BundleLimits(), iterate=False):
    with pytest.raises(BundleError) as e:
        b = open_bundle(source, limits)
        if iterate:
            list(b.frames())
    msg = str(e.value)
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


def edit_json(d: Path, name: str, **changes):
    data = json.loads((d / name).read_text())
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    (d / name).write_text(json.dumps(data))


def test_missing_meta(good):
    (good / "meta.json").unlink()
    expect(good, "meta.json", "missing")


def test_bad_json(good):
    (good / "meta.json").write_text('{"task": "pour_water", ')
    expect(good, "meta.json", "invalid JSON", "line 1")


def test_meta_not_an_object(good):
    (good / "meta.json").write_text("[1, 2]")
    expect(good, "meta.json", "JSON object")


def test_wrong_types(good):
    edit_json(good, "meta.json", fps="thirty")
    expect(good, "meta.json", "'fps'", "must be a number")


def test_object_without_category(good):
    edit_json(good, "meta.json", objects=[{"name": "cup"}])
    expect(good, "meta.json", "objects[0].category", "missing")


def test_duplicate_object(good):
    edit_json(good, "meta.json", objects=[{"name": "cup", "category": "cup"}] * 2)
    expect(good, "meta.json", "repeats object 'cup'")


def test_bad_task_name(good):
    edit_json(good, "meta.json", task="pour water/../x")
    expect(good, "meta.json", "'task'")


def test_unknown_hand(good):
    edit_json(good, "meta.json", hands=["third_hand"])
    expect(good, "meta.json", "'hands'", "third_hand")


def test_missing_camera(good):
    (good / "camera.json").unlink()
    expect(good, "camera.json", "missing")


def test_camera_negative_focal_and_missing_scale(good):
    edit_json(good, "camera.json", fx=-3.0)
    expect(good, "camera.json", "'fx'", "positive")
    edit_json(good, "camera.json", fx=30.0, depth_scale=None)
    expect(good, "camera.json", "'depth_scale'", "missing")


def test_unknown_object_id_in_mask(good):
    m = np.zeros((H, W), np.uint8)
    m[3, 3] = 7
    (good / "masks" / "000002.png").write_bytes(png(m))
    expect(good, "masks/000002.png", "object id 7 unknown", iterate=True)


def test_frame_count_mismatch(good):
    (good / "depth" / "000004.png").unlink()
    expect(good, "frame counts differ", "rgb 5", "depth 4")


def test_gap_in_frame_numbers(good):
    (good / "rgb" / "000002.png").rename(good / "rgb" / "000007.png")
    expect(good, "rgb/", "000002.png missing")


def test_8bit_depth(good):
    (good / "depth" / "000000.png").write_bytes(png(np.full((H, W), 100, np.uint8)))
    expect(good, "depth/000000.png", "16-bit")


def test_wrong_image_size(good):
    (good / "rgb" / "000003.png").write_bytes(png(np.zeros((H + 2, W, 3), np.uint8)))
    expect(good, "rgb/000003.png", f"{W}×{H + 2}", f"camera says {W}×{H}", iterate=True)


def test_segment_out_of_range(good):
    edit_json(good, "meta.json", segment=[2, 9])
    expect(good, "meta.json", "'segment'", "outside the 5 frames")
    edit_json(good, "meta.json", segment=[3, 3])
    expect(good, "'segment'")


def test_corrupt_png(good):
    (good / "rgb" / "000000.png").write_bytes(b"\x89PNG garbage")
    expect(good, "rgb/000000.png", "not a readable PNG")


def test_corrupt_mp4(tmp_path):
    d = write(tmp_path / "v", rgb_video=True)
    data = (d / "rgb.mp4").read_bytes()
    (d / "rgb.mp4").write_bytes(b"\x00" * 64 + data[len(data) // 2:])
    expect(d, "rgb.mp4", "not a readable video")


def test_depth_as_mp4_is_refused(good):
    (good / "depth.mp4").write_bytes(b"whatever")
    expect(good, "depth.mp4", "16-bit")


def test_hands_npz_wrong_shape(good):
    buf = io.BytesIO()
    np.savez(buf, left_hand=np.zeros((T, 20, 3)))
    (good / "hands.npz").write_bytes(buf.getvalue())
    expect(good, "hands.npz", "'left_hand'", "(5, 21, 3)")


def test_hands_npz_in_millimetres(good):
    buf = io.BytesIO()
    np.savez(buf, right_hand=np.full((T, 21, 3), 300.0))
    (good / "hands.npz").write_bytes(buf.getvalue())
    expect(good, "hands.npz", "millimetres")


def test_zip_slip_member(good):
    expect(zip_dir(good, {"../../etc/evil.sh": b"rm -rf /"}), "../../etc/evil.sh", "climbs out")
    expect(zip_dir(good, {"/abs/path.txt": b"x"}), "absolute path")


def test_decompression_bomb(good):
    bomb = zip_dir(good, {"rgb/zeros.bin": bytes(40 * 1024 ** 2)})
    assert len(bomb) < 2 * 1024 ** 2
    expect(bomb, "rgb/zeros.bin", "compression ratio", "max_ratio")


def test_total_size_and_member_caps(good):
    data = zip_dir(good)
    expect(data, "max_total_bytes", limits=BundleLimits(max_total_bytes=10_000))
    expect(data, "max_members", limits=BundleLimits(max_members=5))


def test_not_a_zip_and_missing_path(tmp_path):
    expect(b"this is not a zip", "not a readable zip")
    expect(tmp_path / "nothing_here", "no such bundle")


def test_frames_arguments_are_checked(good):
    with open_bundle(good) as b:
        with pytest.raises(BundleError, match="outside"):
            list(b.frames(0, 99))


def test_stream_present_twice(good, tmp_path):
    v = write(tmp_path / "v", rgb_video=True)
    shutil.copy(v / "rgb.mp4", good / "rgb.mp4")
    expect(good, "both rgb.mp4 and rgb/")


def test_duplicate_zip_member(good):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # zipfile warns about the duplicate name
        data = zip_dir(good, {"meta.json": b"{}"})
    expect(data, "'meta.json' appears twice")


def test_truncated_zip(good):
    data = zip_dir(good)
    expect(data[: len(data) // 2], "not a readable zip")


def test_frames_are_read_lazily(good):
    (good / "rgb" / "000003.png").write_bytes(b"broken")
    with open_bundle(good) as b:                          # only frame 0 is decoded up front
        assert len(list(b.frames(0, 3))) == 3
        with pytest.raises(BundleError, match=r"rgb/000003.png: not a readable PNG"):
            list(b.frames(3, 4))
