"""Recordings uploaded to a real ingest server (POST /v1/demos, detected by content): stored as the same bundle
and sent to perception as the same frames as the demo's own bundle; bad recordings get a 4xx and store nothing."""
from __future__ import annotations

import threading

import httpx
import numpy as np
import pytest

from bikvil_proto.perception import FrameBatch
from bikvil_shared import topics
from bikvil_shared.bundle import open_bundle
from helpers import wait_for
from ingest.conftest import IngestProcess
from recordings.writers import mcap_file, write_realsense, write_ros2


@pytest.fixture
def ingest(bus_env):
    made = []

    def start(**env):
        p = IngestProcess(bus_env, **env).start()
        made.append(p)
        return p
    yield start
    for p in made:
        p.stop()


def _post(srv, data: bytes, filename: str, task: str, **fields):
    return httpx.post(f"{srv.url}/v1/demos", data={"task": task, **fields}, files={"file": (filename, data)},
                      timeout=120)


def _zip_dir(d):
    import io
    import zipfile
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for p in sorted(d.rglob("*")):
            if p.is_file():
                z.write(p, f"{d.name}/{p.relative_to(d)}")
    return buf.getvalue()


def _frames_by_demo(got, demo):
    fbs = sorted((m for k, m in got if isinstance(m, FrameBatch) and m.demo == demo), key=lambda m: m.first)
    return [(fb.rgb[i], fb.depth[i]) for fb in fbs for i in range(len(fb.rgb))]


def test_recording_upload_sends_the_same_frames_as_the_bundle(ingest, make_bus, synth_demo, tmp_path):
    path, frames, K, fps, meta = synth_demo
    bus = make_bus("test-rec-upload")
    got, lock = [], threading.Lock()

    def on(key, msg):
        with lock:
            got.append((key, msg))
    bus.subscribe(topics.DEMO_FRAMES.all(task=meta["task"]), on)
    srv = ingest()
    # the demo's own bundle, cut to its task segment as the recording is
    bundle = tmp_path / "seg"
    from bikvil_shared.bundle_write import BundleWriter
    cam = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": 96, "height": 72,
           "depth_scale": 0.001}
    w = BundleWriter(bundle, {k: meta[k] for k in ("task", "demo", "fps", "objects", "hands")}, cam, fmt="zip",
                     rgb_video=False)
    for rgb, d in frames:
        w.add(rgb, d)
    bpath = w.close()
    r1 = _post(srv, bpath.read_bytes(), "demo.zip", meta["task"])
    assert r1.status_code == 201, r1.text
    objects = ",".join(f"{o['name']}:{o['category']}" for o in meta["objects"])
    uploads = {"bag.mcap": mcap_file(write_ros2(tmp_path / "m", frames, K, fps, storage="mcap")).read_bytes(),
               "bag.zip": _zip_dir(write_ros2(tmp_path / "s", frames, K, fps, storage="sqlite3")),
               "capture.bag": write_realsense(tmp_path / "rs.bag", frames, K, fps).read_bytes()}
    for name, data in uploads.items():
        r = _post(srv, data, name, meta["task"], objects=objects, hands=",".join(meta["hands"]), start="0",
                  end="1000")
        assert r.status_code == 201, (name, r.text)
        j = r.json()
        assert j["kind"] == "bundle"
        d = httpx.get(f"{srv.url}/v1/demos/{j['id']}", timeout=10).json()
        assert d["n_frames"] == len(frames) and d["objects"] == [o["name"] for o in meta["objects"]]
        again = _post(srv, data, name, meta["task"], objects=objects)
        assert again.status_code == 200 and again.json()["duplicate"] is True    # the same recording once
        ref = r1.json()["id"]
        assert wait_for(lambda: len(_frames_by_demo(got, j["id"])) == len(frames)
                        and len(_frames_by_demo(got, ref)) == len(frames), 60)
        assert _frames_by_demo(got, j["id"]) == _frames_by_demo(got, ref), name
    blob = next((srv.env_path() / "ingest" / "blobs").glob("*.zip"))
    with open_bundle(blob) as b:
        assert b.n_frames == len(frames)


BAD = ["no_depth", "depth_format", "no_calibration", "never_pair", "truncated", "empty_segment", "too_many_frames"]


def _bad(kind: str, tmp, frames, K, fps):
    """(upload bytes, filename, form fields, what the message must say) of one bad recording."""
    f = frames[:4]
    if kind == "no_depth":
        return mcap_file(write_ros2(tmp / "a", f, K, fps, storage="mcap", depth_topic="")), {}, "no depth stream"
    if kind == "depth_format":
        return mcap_file(write_ros2(tmp / "b", f, K, fps, storage="mcap", depth_encoding="mono8")), {}, \
            "depth encoding 'mono8' is not supported"
    if kind == "no_calibration":
        return write_realsense(tmp / "c.bag", f, K, fps, with_info=False), {}, "no calibration"
    if kind == "never_pair":
        return mcap_file(write_ros2(tmp / "d", f, K, fps, storage="mcap", depth_offset_s=0.03)), {}, \
            "never pair within 20 ms"
    if kind == "truncated":
        p = write_realsense(tmp / "e.bag", f, K, fps)
        p.write_bytes(p.read_bytes()[: p.stat().st_size * 2 // 3])
        return p, {}, "truncated"
    if kind == "empty_segment":
        return mcap_file(write_ros2(tmp / "g", f, K, fps, storage="mcap")), {"start": "5", "end": "6"}, \
            "empty segment"
    if kind == "too_many_frames":
        return mcap_file(write_ros2(tmp / "h", frames[:8], K, fps, storage="mcap")), {}, "max_frames"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", BAD)
def test_bad_recording_upload_is_refused_and_nothing_stored(kind, ingest, synth_demo, tmp_path):
    _p, frames, K, fps, meta = synth_demo
    srv = ingest(BIKVIL_RECORDING_MAX_FRAMES="5")
    path, fields, says = _bad(kind, tmp_path, frames, K, fps)
    r = _post(srv, path.read_bytes(), path.name, "pour", objects="cup", **fields)
    assert 400 <= r.status_code < 500, r.text
    j = r.json()
    assert j["error"] in ("bad_recording", "too_large") and says in j["message"] and path.name in j["message"], j
    assert (r.status_code == 413) == (kind == "too_many_frames")
    assert httpx.get(f"{srv.url}/v1/tasks", timeout=10).json() == [] or \
        all(not t["demos"] for t in httpx.get(f"{srv.url}/v1/tasks", timeout=10).json())
    assert not list((srv.env_path() / "ingest" / "blobs").glob("*")) if (srv.env_path() / "ingest" / "blobs").exists() \
        else True
