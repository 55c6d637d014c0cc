"""Bad recordings: `bikvil import` ends with one line naming the file and what is wrong, writes nothing; limits
are checked while reading (the reader stops at the first frame over a limit)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bikvil_shared.recordings import RecordingError, RecordingLimits
from bikvil_shared.recordings.common import Budget, RecordingLimitError, pair_frames
from recordings.writers import k4a_calibration, mcap_file, write_mkv, write_realsense, write_ros2

KC = np.array([[611.8, 0, 639.3], [0, 611.9, 365.9], [0, 0, 1.0]])
KD = np.array([[504.6, 0, 332.8], [0, 504.7, 348.8], [0, 0, 1.0]])


def _mkv(tmp, name, **kw):
    colors = [np.full((720, 1280, 3), 100 + 10 * i, np.uint8) for i in range(3)]
    depths = [np.full((576, 640), 0.8, np.float32) for _ in range(3)]
    cal = kw.pop("calibration", k4a_calibration(KC, KD, np.eye(3), np.zeros(3)))
    return write_mkv(tmp / name, colors, depths, [0.1, 0.15, 0.2], cal, **kw)


def _case(kind: str, tmp, frames, K, fps):
    """(recording path, extra CLI args, words the one-line error must contain)."""
    f = frames[:4]
    if kind == "mkv_no_depth":
        return _mkv(tmp, "a.mkv", with_depth=False), [], "no depth stream"
    if kind == "mkv_depth_8bit":
        return _mkv(tmp, "b.mkv", depth_fmt="gray"), [], "DEPTH track: depth as rawvideo/gray is not supported"
    if kind == "mkv_no_calibration":
        return _mkv(tmp, "c.mkv", calibration=None), [], "no calibration (attachment calibration.json missing)"
    if kind == "mkv_never_pair":
        return _mkv(tmp, "d.mkv", depth_times=[0.4, 0.45, 0.5]), [], "never pair within 20 ms"
    if kind == "mkv_truncated":
        p = _mkv(tmp, "e.mkv")
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
        return p, [], "truncated Matroska file"
    if kind == "mkv_empty_segment":
        return _mkv(tmp, "f.mkv"), ["--start", "3", "--end", "4"], "empty segment"
    if kind == "mkv_too_large":
        return _mkv(tmp, "g.mkv"), ["--env", "BIKVIL_RECORDING_MAX_PIXELS=400000"], "max_pixels"
    if kind == "ros2_no_calibration":
        return write_ros2(tmp / "h", f, K, fps, with_info=False), [], "no calibration"
    if kind == "ros2_truncated":
        p = mcap_file(write_ros2(tmp / "i", f, K, fps, storage="mcap"))
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
        return p, [], "truncated"
    if kind == "ros2_depth_format":
        return write_ros2(tmp / "j", f, K, fps, depth_encoding="mono8"), [], "depth encoding 'mono8' is not supported"
    if kind == "realsense_no_depth_scale":
        return write_realsense(tmp / "k.bag", f, K, fps, with_scale=False), [], "no calibration (depth scale"
    if kind == "not_a_recording":
        p = tmp / "notes.mkv"
        p.write_bytes(b"hello, this is text")
        return p, [], "not a recording"
    raise AssertionError(kind)


CASES = ["mkv_no_depth", "mkv_depth_8bit", "mkv_no_calibration", "mkv_never_pair", "mkv_truncated",
         "mkv_empty_segment", "mkv_too_large", "ros2_no_calibration", "ros2_truncated", "ros2_depth_format",
         "realsense_no_depth_scale", "not_a_recording"]


@pytest.mark.parametrize("kind", CASES)
def test_cli_refuses_with_one_line(kind, synth_demo, tmp_path):
    import os
    _p, frames, K, fps, _meta = synth_demo
    src, args, says = _case(kind, tmp_path, frames, K, fps)
    env = dict(os.environ)
    if args[:1] == ["--env"]:
        k, v = args[1].split("=")
        env[k], args = v, args[2:]
    out = tmp_path / "out.zip"
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "import", str(src), "--out", str(out), "--objects", "cup"]
                       + args, capture_output=True, text=True, timeout=300, env=env)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert says in lines[0] and src.name in lines[0], lines[0]
    assert not out.exists()


def test_limits_are_checked_while_reading():
    """pair_frames stops at the first pair over max_frames: the rest of a long recording is never read."""
    pulled = []

    def events():
        for i in range(10_000):
            pulled.append(i)
            t = i / 30
            yield "color", t, lambda: np.zeros((2, 2, 3), np.uint8)
            yield "depth", t, lambda: np.zeros((2, 2), np.float32)

    lim = RecordingLimits(max_frames=5)
    with pytest.raises(RecordingLimitError, match="more than 5 colour/depth frames"):
        for _f in pair_frames(events(), lim.pair_tolerance_s, Budget(lim, "long.bag"), where="long.bag"):
            pass
    assert len(pulled) < 10
    b = Budget(RecordingLimits(max_decoded_bytes=1000), "x")
    b.image(10, 10, 4, "COLOR")
    with pytest.raises(RecordingLimitError, match="max_decoded_bytes"):
        b.image(20, 20, 4, "COLOR")                 # refused before this image is decoded
    with pytest.raises(RecordingError, match="is empty"):
        b.image(0, 10, 2, "DEPTH")


def test_bad_limit_settings_are_named():
    with pytest.raises(ValueError, match="BIKVIL_RECORDING_MAX_FRAMES"):
        RecordingLimits.from_env({"BIKVIL_RECORDING_MAX_FRAMES": "many"})
    with pytest.raises(ValueError, match="pair_tolerance_s must be positive"):
        RecordingLimits.from_env({}, pair_tolerance_s=-1.0)


def test_compressed_colour_is_size_checked_before_decoding(synth_demo, tmp_path):
    import cv2

    from bikvil_shared.recordings import ImportOptions, import_path
    from bikvil_shared.recordings.rosbag import compressed_size
    _p, frames, K, fps, _meta = synth_demo
    for ext in (".png", ".jpg"):
        ok, buf = cv2.imencode(ext, frames[0][0])
        assert compressed_size(buf.tobytes()) == (96, 72)
    assert compressed_size(b"GIF89a....") is None
    bag = mcap_file(write_ros2(tmp_path / "c", frames[:3], K, fps, storage="mcap", compressed=True))
    with pytest.raises(RecordingLimitError, match="96×72 image has more than 1000 pixels"):
        import_path(bag, tmp_path / "x.zip", ImportOptions(task="t", start=0, end=10,
                                                           limits=RecordingLimits(max_pixels=1000)))
    assert not (tmp_path / "x.zip").exists()
