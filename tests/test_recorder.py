"""Recorder → MCAP → replay reproduces the messages byte-equal and in order; rotation; Foxglove export."""
import json
import subprocess
import sys
import time

import numpy as np
from mcap.reader import make_reader

from bikvil_proto import NDArray, Progress, encode
from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_recorder.foxglove import export
from bikvil_recorder.mcapio import Record, RotatingWriter, RotationSettings, read
from bikvil_recorder.recorder import Recorder
from bikvil_recorder.replay import replay

from helpers import wait_for


def payloads(n=30):
    out = [encode(Progress(job=f"j{i}", stage="s", done=i, total=n)) for i in range(n)]
    out.append(encode(NDArray.from_numpy(np.random.default_rng(1).random((200, 300)).astype(np.float32))))
    out.append(b"\x01\x02 not msgpack at all")
    return out


def test_record_then_replay_byte_equal(make_bus, tmp_path):
    src, rec_bus = make_bus("src"), make_bus("recorder")
    rec = Recorder(rec_bus, tmp_path / "rec", "bikvil/test/rec/**")
    time.sleep(0.4)
    sent = payloads()
    pub = src.publisher("bikvil/test/rec/a")
    for p in sent:
        pub.put(p)
    assert wait_for(lambda: rec.count == len(sent), timeout=10)
    path = rec.close()
    assert path.suffix == ".mcap" and not list((tmp_path / "rec").glob("*.active"))
    records = list(read(path))
    assert [r.data for r in records] == sent
    assert records[0].type == "progress.v1" and records[-1].type == "bikvil.unknown"

    # replay into a fresh session
    fresh, player = make_bus("fresh"), make_bus("player")
    got = []
    fresh.subscribe_raw("bikvil/test/rec/**", lambda s: got.append(s.payload.to_bytes()))
    time.sleep(0.4)
    t0 = time.monotonic()
    n = replay(path, lambda k, d: player.put(k, d), speed=0)
    assert n == len(sent)
    assert wait_for(lambda: len(got) == len(sent), timeout=10)
    assert got == sent
    assert time.monotonic() - t0 < 5


def test_replay_keeps_recorded_rate(tmp_path):
    w = RotatingWriter(tmp_path)
    base = time.time_ns()
    for i in range(5):
        w.write(Record("bikvil/x", "progress.v1", b"%d" % i, base + i * 100_000_000, base))
    path = w.close()
    stamps = []
    t0 = time.monotonic()
    replay(path, lambda k, d: stamps.append(time.monotonic() - t0), speed=1.0)
    assert 0.38 < stamps[-1] < 0.8          # 4 gaps of 100 ms at the recorded rate
    stamps.clear()
    t0 = time.monotonic()
    replay(path, lambda k, d: stamps.append(time.monotonic() - t0), speed=4.0)
    assert stamps[-1] < 0.3


def test_rotation_by_size_and_active_file(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(max_bytes=20_000, chunk_size=4096))
    assert w.active.exists() and not w.path.exists()          # readers only see complete files
    for i in range(200):
        w.write(Record("bikvil/x", "bikvil.unknown", np.random.default_rng(i).bytes(500), time.time_ns(), 0))
    w.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) >= 3 and not list(tmp_path.glob("*.active"))
    assert sum(1 for f in files for _ in read(f)) == 200


def test_export_foxglove(tmp_path):
    import cv2
    img = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes()
    fb = FrameBatch(task="t", demo="d", first=0, total=1, fps=30, objects=["cup"],
                    camera=CameraInfo(width=8, height=8, fx=1, fy=1, cx=4, cy=4), rgb=[img], depth=[img])
    w = RotatingWriter(tmp_path / "in")
    now = time.time_ns()
    w.write(Record("bikvil/demo/t/d/frames", "perception.frames.v1", encode(fb), now, now))
    w.write(Record("bikvil/x", "progress.v1", encode(Progress(job="j", stage="s", done=1, total=1)), now + 1, now))
    w.write(Record("bikvil/y", "bikvil.unknown", b"\xff\x00", now + 2, now))
    src = w.close()
    out = tmp_path / "fox.mcap"
    assert export(src, out) == 4
    with open(out, "rb") as f:
        msgs = list(make_reader(f).iter_messages())
    encodings = {c.message_encoding for _, c, _ in msgs}
    assert encodings == {"json"}
    names = {s.name for s, _, _ in msgs}
    assert {"foxglove.CompressedImage", "perception.frames.v1", "progress.v1", "bikvil.raw"} <= names
    img_msg = next(json.loads(m.data) for s, _, m in msgs if s.name == "foxglove.CompressedImage")
    assert img_msg["format"] == "png" and img_msg["data"]
    for s, _, m in msgs:
        assert s.encoding == "jsonschema" and json.loads(s.data)
        json.loads(m.data)


def test_recorder_process_and_cli(bus_env, make_bus, tmp_path):
    """The recorder service as its own process, and the `bikvil replay` command."""
    out = tmp_path / "recs"
    p = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", str(out), "--key", "bikvil/test/proc/**"],
                         env=bus_env)
    src = make_bus("src")
    assert wait_for(lambda: any(s == "recorder" for s, _ in src.alive()), timeout=10)
    time.sleep(0.5)
    for i in range(10):
        src.put("bikvil/test/proc/x", encode(Progress(job="p", stage="s", done=i, total=10)))
    time.sleep(1.0)
    p.terminate()
    assert p.wait(15) == 0
    files = list(out.glob("*.mcap"))
    assert len(files) == 1 and len(list(read(files[0]))) == 10
    got = []
    make_bus("sink").subscribe_raw("bikvil/test/proc/**", lambda s: got.append(s.payload.to_bytes()))
    time.sleep(0.3)
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "replay", str(files[0]), "--speed", "0",
                        "--connect", bus_env["BIKVIL_ZENOH_CONNECT"]], capture_output=True, text=True, env=bus_env)
    assert r.returncode == 0, r.stderr
    assert wait_for(lambda: len(got) == 10)
    bad = subprocess.run([sys.executable, "-m", "bikvil_cli", "replay", str(tmp_path / "nope.mcap")],
                         capture_output=True, text=True, env=bus_env)
    assert bad.returncode == 2 and "error:" in bad.stderr and "Traceback" not in bad.stderr


def test_rotation_by_age(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(max_age_s=0.2))
    w.write(Record("bikvil/x", "bikvil.unknown", b"a", time.time_ns(), 0))
    time.sleep(0.3)
    w.write(Record("bikvil/x", "bikvil.unknown", b"b", time.time_ns(), 0))   # older than 0.2 s: a new file
    w.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2 and [r.data for f in files for r in read(f)] == [b"a", b"b"]
