"""Recorder → MCAP → replay reproduces the messages byte-equal and in order; rotation; Foxglove export."""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from bikvil_proto import NDArray, Progress, encode
from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_recorder.foxglove import export
from bikvil_recorder.mcapio import Record, RotatingWriter, RotationSettings, read
from bikvil_recorder.recorder import Recorder
from bikvil_recorder.replay import replay, schedule

from helpers import wait_for, wait_subscribed, wait_unsubscribed


def payloads(n=30):
    out = [encode(Progress(job=f"j{i}", stage="s", done=i, total=n)) for i in range(n)]
    out.append(encode(NDArray.from_numpy(np.random.default_rng(1).random((200, 300)).astype(np.float32))))
    out.append(b"\x01\x02 not msgpack at all")
    return out


def test_record_then_replay_byte_equal(make_bus, tmp_path):
    src, rec_bus = make_bus("src"), make_bus("recorder")
    rec = Recorder(rec_bus, tmp_path / "rec", "bikvil/test/rec/**")
    assert wait_subscribed(src, "bikvil/test/rec/a")
    sent = payloads()
    pub = src.publisher("bikvil/test/rec/a")
    for p in sent:
        pub.put(p)
    assert wait_for(lambda: rec.count == len(sent), timeout=10)
    path = rec.close()
    assert path.suffix == ".mcap" and not list((tmp_path / "rec").glob("*.active"))
    records = list(read(path))
    assert [r.data for r in records] == sent
    assert records[0].type == Progress.__struct_config__.tag and records[-1].type == "bikvil.unknown"

    # replay into a fresh session: first the recorder's subscription is gone (closing it undeclares it), so the
    # player's matching status can only come from the fresh subscriber (else a put may reach the router before
    # the fresh subscription does, and be dropped there)
    fresh, player = make_bus("fresh"), make_bus("player")
    assert wait_unsubscribed(player, "bikvil/test/rec/a")
    got = []
    fresh.subscribe_raw("bikvil/test/rec/**", lambda s: got.append(s.payload.to_bytes()))
    assert wait_subscribed(player, "bikvil/test/rec/a")
    n = replay(path, lambda k, d: player.put(k, d), speed=0)
    assert n == len(sent)
    assert wait_for(lambda: len(got) == len(sent), timeout=10)
    assert got == sent


def test_replay_keeps_recorded_rate(tmp_path):
    """The schedule is the recorded spacing / speed, and replay never sends a message before its time (how late
    it is on a loaded machine is a figure of bench/bench_stream.py, not asserted here)."""
    w = RotatingWriter(tmp_path)
    base = time.time_ns()
    for i in range(5):
        w.write(Record("bikvil/x", "progress.v1", b"%d" % i, base + i * 100_000_000, base))
    path = w.close()
    for speed, gap in ((1.0, 0.1), (4.0, 0.025)):
        delays = [d for d, _ in schedule(read(path), speed)]
        assert delays == pytest.approx([i * gap for i in range(5)])
        stamps, data = [], []
        t0 = time.monotonic()
        replay(path, lambda k, d: (stamps.append(time.monotonic() - t0), data.append(d)), speed=speed)
        assert data == [b"%d" % i for i in range(5)]
        assert all(s >= d for s, d in zip(stamps, delays)), (stamps, delays)     # never early
    assert [d for d, _ in schedule(read(path), 0)] == [0.0] * 5                 # speed 0: no waits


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
    w.write(Record("bikvil/demo/t/d/frames", FrameBatch.__struct_config__.tag, encode(fb), now, now))
    tag = Progress.__struct_config__.tag
    w.write(Record("bikvil/x", tag, encode(Progress(job="j", stage="s", done=1, total=1)), now + 1, now))
    w.write(Record("bikvil/y", "bikvil.unknown", b"\xff\x00", now + 2, now))
    src = w.close()
    out = tmp_path / "fox.mcap"
    assert export(src, out) == 4
    with open(out, "rb") as f:
        msgs = list(make_reader(f).iter_messages())
    encodings = {c.message_encoding for _, c, _ in msgs}
    assert encodings == {"json"}
    names = {s.name for s, _, _ in msgs}
    assert {"foxglove.CompressedImage", FrameBatch.__struct_config__.tag, tag, "bikvil.raw"} <= names
    img_msg = next(json.loads(m.data) for s, _, m in msgs if s.name == "foxglove.CompressedImage")
    assert img_msg["format"] == "png" and img_msg["data"]
    for s, _, m in msgs:
        assert s.encoding == "jsonschema" and json.loads(s.data)
        json.loads(m.data)


def _replay_cli(make_bus, bus_env, key: str, file) -> list[bytes]:
    """`bikvil replay FILE --speed 0` into a fresh subscriber of ``key``; the payloads it receives (filling)."""
    got: list[bytes] = []
    make_bus("sink").subscribe_raw(key, lambda s: got.append(s.payload.to_bytes()))
    assert wait_subscribed(make_bus("probe"), key.replace("**", "x"))   # the router knows the sink
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "replay", str(file), "--speed", "0",
                        "--connect", bus_env["BIKVIL_ZENOH_CONNECT"]], capture_output=True, text=True, env=bus_env)
    assert r.returncode == 0, r.stderr
    return got


def test_recorder_process_and_cli(bus_env, make_bus, tmp_path):
    """The recorder service as its own process, and the `bikvil replay` command."""
    out = tmp_path / "recs"
    p = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", str(out), "--key", "bikvil/test/proc/**",
                          "--flush-s", "0.1"], env=bus_env)
    src = make_bus("src")
    assert wait_for(lambda: any(s == "recorder" for s, _ in src.alive()), timeout=10)
    assert wait_subscribed(src, "bikvil/test/proc/x")
    for i in range(10):
        src.put("bikvil/test/proc/x", encode(Progress(job="p", stage="s", done=i, total=10)))
    active = lambda: next(out.glob("*.mcap.active"), None)   # noqa: E731 (the file being written)
    assert wait_for(lambda: active() and len(list(read(active()))) == 10, timeout=10)   # all 10 recorded
    p.terminate()
    assert p.wait(15) == 0
    files = list(out.glob("*.mcap"))
    assert len(files) == 1 and len(list(read(files[0]))) == 10
    got = _replay_cli(make_bus, bus_env, "bikvil/test/proc/**", files[0])
    assert wait_for(lambda: len(got) == 10)
    bad = subprocess.run([sys.executable, "-m", "bikvil_cli", "replay", str(tmp_path / "nope.mcap")],
                         capture_output=True, text=True, env=bus_env)
    assert bad.returncode == 2 and "error:" in bad.stderr and "Traceback" not in bad.stderr


def test_rotation_by_age(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(max_age_s=0.2))
    w.write(Record("bikvil/x", "bikvil.unknown", b"a", time.time_ns(), 0))
    time.sleep(0.3)   # the subject: the file grows older than max_age_s (no condition to wait for; never flaky)
    w.write(Record("bikvil/x", "bikvil.unknown", b"b", time.time_ns(), 0))   # older than 0.2 s: a new file
    w.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2 and [r.data for f in files for r in read(f)] == [b"a", b"b"]


# ---- readable while recording, retention -------------------------------------------------------------------
from bikvil_recorder.mcapio import complete_prefix, recordings  # noqa: E402
from bikvil_recorder.retention import FileInfo, RetentionSettings, enforce, to_delete  # noqa: E402
from bikvil_recorder.settings import RecorderSettings  # noqa: E402


def _rec(i: int, size: int = 200) -> Record:
    return Record("bikvil/x", "bikvil.unknown", np.random.default_rng(i).bytes(size), time.time_ns() + i, 0)


def test_active_file_reads_up_to_its_last_complete_chunk(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(flush_s=3600, chunk_size=1 << 20))
    assert list(read(w.active)) == []                       # nothing flushed yet: empty, not an error
    for i in range(10):
        w.write(_rec(i))
    assert list(read(w.active)) == []                       # still in the chunk being built
    w.flush()
    got = list(read(w.active))
    assert [r.data for r in got] == [_rec(i).data for i in range(10)] and got[0].key == "bikvil/x"
    first = w.active.stat().st_size
    for i in range(10, 15):
        w.write(_rec(i))
    w.flush()
    assert len(list(read(w.active))) == 15
    # a chunk torn in the middle (the writer was caught mid-write): the complete chunks before it are read
    data = w.active.read_bytes()
    with open(w.active, "rb") as f:
        whole = complete_prefix(f)
    assert whole == len(data)
    torn = tmp_path / "torn.mcap.active"
    torn.write_bytes(data[:(first + len(data)) // 2])
    assert len(list(read(torn))) == 10
    (tmp_path / "junk.mcap.active").write_bytes(b"not an mcap file")
    with pytest.raises(ValueError, match="not an MCAP file"):
        list(read(tmp_path / "junk.mcap.active"))
    (tmp_path / "junk.mcap.active").unlink()
    torn.unlink()
    # the directory lists the active file too; once it is completed, its old name still reads (the complete file)
    assert recordings(tmp_path) == [w.active]
    active = w.active
    done = w.close()
    assert not active.exists() and len(list(read(active))) == 15 and len(list(read(done))) == 15


def test_writer_flushes_on_its_own_when_idle(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(flush_s=0.05))
    w.write(_rec(0))
    assert wait_for(lambda: (w.tick(), len(list(read(w.active))))[1] == 1, timeout=5, interval=0.02)
    w.close()


def _files(*spec):  # (name, size, age in s)
    return [FileInfo(Path(n), size, 1000.0 - age) for n, size, age in spec]


def test_retention_deletes_oldest_first_by_age_and_total_size():
    s = RetentionSettings(keep_bytes=100, keep_age_s=50)
    files = _files(("c", 10, 5), ("a", 10, 60), ("b", 40, 30), ("d", 30, 1))
    assert to_delete(files, 0, 1000.0, s) == [Path("a")]                          # older than 50 s
    assert to_delete(files, 30, 1000.0, s) == [Path("a"), Path("b")]              # 110 B with the active 30 B
    assert to_delete(files, 200, 1000.0, s) == [Path("a"), Path("b"), Path("c"), Path("d")]  # never the active
    assert to_delete(files, 0, 1000.0, RetentionSettings(keep_bytes=0, keep_age_s=0)) == []  # 0 = no limit
    assert to_delete(_files(("a", 100, 50)), 0, 1000.0, s) == []                  # exactly at both limits: kept


def test_retention_in_a_folder_touches_only_recorder_files(tmp_path):
    import os

    old = time.time() - 3600
    for name in ("bikvil-1.mcap", "bikvil-2.mcap.active", "mine.mcap", "bikvil-notes.txt"):
        (tmp_path / name).write_bytes(b"x" * 10)
        os.utime(tmp_path / name, (old, old))
    (tmp_path / "bikvil-3.mcap").write_bytes(b"x" * 10)
    gone = enforce(tmp_path, "bikvil", None, RetentionSettings(keep_bytes=0, keep_age_s=60))
    assert sorted(p.name for p in gone) == ["bikvil-1.mcap", "bikvil-2.mcap.active"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bikvil-3.mcap", "bikvil-notes.txt", "mine.mcap"]


def test_writer_applies_retention_when_it_rotates(tmp_path):
    w = RotatingWriter(tmp_path, settings=RotationSettings(max_bytes=3000, chunk_size=1024),
                       retention=RetentionSettings(keep_bytes=9000, keep_age_s=0))
    for i in range(120):
        w.write(_rec(i, 300))
    w.close()
    files = list(tmp_path.glob("*.mcap"))
    assert len(w.completed) > len(files) >= 2, "old files were not deleted"
    kept = sorted(files, key=lambda f: f.name)
    assert kept == sorted(w.completed, key=lambda f: f.name)[-len(kept):]          # the newest were kept
    assert sum(f.stat().st_size for f in files) <= 9000 + 3000 + 2048               # keep + one file + summary


def test_recorder_settings_from_env_and_bad_values():
    s = RecorderSettings.from_env({"BIKVIL_DATA_DIR": "/d", "BIKVIL_RECORD_MAX_MB": "1.5", "BIKVIL_RECORD_FLUSH_S": "0.5",
                                   "BIKVIL_RECORD_KEEP_MB": "0", "BIKVIL_RECORD_KEEP_AGE_S": "60"})
    assert s.dir == "/d/recordings" and s.rotation.max_bytes == int(1.5 * 1024 * 1024)
    assert s.rotation.flush_s == 0.5 and s.retention.keep_bytes == 0 and s.retention.keep_age_s == 60
    with pytest.raises(ValueError, match="BIKVIL_RECORD_FLUSH_S"):
        RecorderSettings.from_env({"BIKVIL_RECORD_FLUSH_S": "0"})
    with pytest.raises(ValueError, match="BIKVIL_RECORD_KEEP_MB"):
        RecorderSettings.from_env({"BIKVIL_RECORD_KEEP_MB": "lots"})
    with pytest.raises(ValueError, match="keep_age_s"):
        RecorderSettings.from_env({"BIKVIL_RECORD_KEEP_AGE_S": "-1"})


def test_export_and_replay_the_active_file_of_a_running_recorder(bus_env, make_bus, tmp_path):
    """`bikvil export-foxglove` and `bikvil replay` on the file a running recorder is writing."""
    out = tmp_path / "recs"
    p = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", str(out), "--key", "bikvil/test/live/**",
                          "--flush-s", "0.2"], env=bus_env)
    try:
        src = make_bus("src")
        assert wait_for(lambda: any(s == "recorder" for s, _ in src.alive()), timeout=20)
        sent = [encode(Progress(job="live", stage="s", done=i, total=20)) for i in range(20)]
        active = []

        def recorded() -> int:       # publish until the recorder has them all (its subscription may be late)
            active[:] = list(out.glob("*.mcap.active"))
            n = len(list(read(active[0]))) if active else 0
            if n == 0:
                for d in sent:
                    src.put("bikvil/test/live/x", d)
            return n

        assert wait_for(lambda: recorded() >= len(sent), timeout=20, interval=0.3)
        assert p.poll() is None and active[0].name.endswith(".mcap.active")        # still recording
        fox = tmp_path / "fox.mcap"
        r = subprocess.run([sys.executable, "-m", "bikvil_cli", "export-foxglove", str(active[0]), str(fox)],
                           capture_output=True, text=True, env=bus_env)
        assert r.returncode == 0, r.stderr
        with open(fox, "rb") as f:
            msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
        assert len(msgs) >= len(sent) and {m["done"] for m in msgs} == set(range(20))
        got = _replay_cli(make_bus, bus_env, "bikvil/test/live/**", active[0])
        assert wait_for(lambda: set(sent) <= set(got), timeout=10)
        assert p.poll() is None
    finally:
        p.terminate()
        assert p.wait(15) == 0
    assert not list(out.glob("*.active")) and len(list(read(next(out.glob("*.mcap"))))) >= len(sent)
