"""A synthetic demo written as each recording format (by rosbags / PyAV, as the cameras' tools write them),
imported: the bundle holds the same frames, camera, fps and segment as the demo's own bundle."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bikvil_shared.bundle import open_bundle
from bikvil_shared.recordings import ImportOptions, detect_path, import_path
from recordings.writers import mcap_file, write_realsense, write_ros2


def _opts(meta, **kw) -> ImportOptions:
    return ImportOptions(task=meta["task"], demo=meta["demo"], objects=[(o["name"], o["category"])
                                                                         for o in meta["objects"]],
                         hands=meta["hands"], **kw)


def _same_frames(bundle: Path, frames, K, fps):
    with open_bundle(bundle) as b:
        assert b.n_frames == len(frames)
        np.testing.assert_allclose(b.camera.K, K, atol=1e-9)
        assert abs(b.meta.fps - fps) < 1e-3
        assert b.meta.segment == (0, len(frames))
        for (i, rgb, depth, _m), (rgb0, d0) in zip(b.frames(), frames):
            assert np.array_equal(rgb, rgb0), f"frame {i}: colour differs"
            np.testing.assert_array_equal(np.nan_to_num(depth), np.nan_to_num(d0), err_msg=f"frame {i}: depth")


def _bag(kind: str, tmp: Path, frames, K, fps) -> Path:
    if kind == "ros2-sqlite3":
        return write_ros2(tmp / "bag_db3", frames, K, fps, storage="sqlite3")
    if kind == "ros2-mcap":
        return write_ros2(tmp / "bag_mcap", frames, K, fps, storage="mcap")
    if kind == "mcap-file":
        return mcap_file(write_ros2(tmp / "bag_m", frames, K, fps, storage="mcap", compressed=True,
                                    depth_encoding="32FC1"))
    if kind == "realsense":
        return write_realsense(tmp / "rs.bag", frames, K, fps)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind,detected", [("ros2-sqlite3", "ros2-dir"), ("ros2-mcap", "ros2-dir"),
                                           ("mcap-file", "mcap"), ("realsense", "ros1")])
def test_format_round_trip_gives_the_same_bundle(kind, detected, synth_demo, tmp_path):
    _path, frames, K, fps, meta = synth_demo
    src = _bag(kind, tmp_path, frames, K, fps)
    assert detect_path(src) == detected
    res = import_path(src, tmp_path / "out.zip", _opts(meta, start=0.0, end=1e6))
    assert res.n_frames == len(frames)
    _same_frames(res.path, frames, K, fps)
    with open_bundle(res.path) as b:
        m = json.loads(b.store.read("meta.json"))
    assert m["objects"] == meta["objects"] and m["hands"] == meta["hands"] and m["task"] == meta["task"]
    np.testing.assert_allclose(m["recording"]["frame_times_s"], np.arange(len(frames)) / fps, atol=1e-6)


def test_realsense_registers_depth_of_a_shifted_depth_camera(synth_demo, tmp_path):
    """Depth camera 2 cm to the colour camera's left (pure translation, same K): the registered depth equals
    the colour camera's own depth wherever both see the (smooth) scene."""
    _p, frames, K, fps, meta = synth_demo
    b = 0.02
    # depth camera frame = colour frame shifted by -b in x: a point X_c is X_d = X_c + (b, 0, 0) in the depth camera
    depth_frames = []
    for _rgb, d in frames[:3]:
        H, W = d.shape
        v, u = np.mgrid[0:H, 0:W].astype(float)
        z = np.nan_to_num(d)
        ud = np.round(u + K[0, 0] * b / np.where(z > 0, z, np.inf)).astype(int)
        out = np.zeros_like(z)
        ok = (z > 0) & (ud >= 0) & (ud < W)
        order = np.argsort(-z[ok])   # nearest written last
        out[v[ok].astype(int)[order], ud[ok][order]] = z[ok][order]
        depth_frames.append(out.astype(np.float32))
    # colour pose relative to the depth (reference) stream: p_ref = R p_colour + t with t = (b, 0, 0)
    src = write_realsense(tmp_path / "rs.bag", frames[:3], K, fps, color_to_ref=(np.eye(3), np.array([b, 0, 0])),
                          depth_frames=depth_frames)
    res = import_path(src, tmp_path / "o.zip", _opts(meta, start=0, end=100))
    with open_bundle(res.path) as bd:
        for (_i, _rgb, dep, _m), (_c, d0) in zip(bd.frames(), frames[:3]):
            both = (np.nan_to_num(dep) > 0) & (np.nan_to_num(d0) > 0)
            assert both.mean() > 0.8
            err = np.abs(dep[both] - d0[both])
            assert np.median(err) < 0.002 and (err < 0.01).mean() > 0.95


def test_topics_named_when_ambiguous(synth_demo, tmp_path):
    from bikvil_shared.recordings import RecordingError
    _p, frames, K, fps, meta = synth_demo
    bag = write_ros2(tmp_path / "amb", frames[:4], K, fps, extra_image_topics=["/camera/infra1/image_rect_raw"])
    with pytest.raises(RecordingError, match="several colour image topics .*--color-topic"):
        import_path(bag, tmp_path / "x.zip", _opts(meta, start=0, end=10))
    res = import_path(bag, tmp_path / "x.zip", _opts(meta, start=0, end=10, color_topic="/camera/color/image_raw"))
    assert res.n_frames == 4 and res.info["color_topic"] == "/camera/color/image_raw"


def test_start_end_cut_and_motion_segment(synth_demo, tmp_path):
    """--start/--end keep the colour images inside [start, end) s; without them the moving part is found."""
    path, frames, K, fps, meta = synth_demo
    bag = write_ros2(tmp_path / "cut", frames, K, fps, storage="mcap")
    res = import_path(bag, tmp_path / "c.zip", _opts(meta, start=0.5, end=1.5))
    assert res.n_frames == len([i for i in range(len(frames)) if 0.5 <= i / fps < 1.5])
    # three still frames (the first frame repeated) before and after: the motion segment leaves them out
    still = [frames[0]] * 20 + list(frames) + [frames[-1]] * 20
    bag2 = write_ros2(tmp_path / "still", still, K, fps)
    res2 = import_path(bag2, tmp_path / "s.zip", _opts(meta))
    s, e = res2.segment
    margin = round(0.5 * fps)
    assert res2.n_frames == len(still)
    assert 20 - margin - 1 <= s <= 20 and 20 + len(frames) - 1 <= e <= 20 + len(frames) + margin + 1


def test_cli_import_and_one_line_errors(synth_demo, tmp_path):
    _p, frames, K, fps, meta = synth_demo
    bag = write_ros2(tmp_path / "cli", frames[:5], K, fps)
    exe = [sys.executable, "-m", "bikvil_cli"]
    out = tmp_path / "b.zip"
    r = subprocess.run(exe + ["import", str(bag), "--out", str(out), "--task", "place_spoon_1", "--objects",
                              "spoon,plate", "--start", "0", "--end", "10"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "5 frames" in r.stdout
    with open_bundle(out) as b:
        assert b.meta.objects == [("spoon", "spoon"), ("plate", "plate")] and b.n_frames == 5
    bad = tmp_path / "nodepth"
    write_ros2(bad, frames[:3], K, fps, depth_topic="")
    r = subprocess.run(exe + ["import", str(bad), "--out", str(tmp_path / "n.zip")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nodepth" in lines[0] and "no depth stream" in lines[0], r.stderr
    assert not (tmp_path / "n.zip").exists()
