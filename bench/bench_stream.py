"""A 640×480 RGB-D camera stream at 30 fps through a router with the recorder on: frames lost, latency.

Run: .venv/bin/python bench/bench_stream.py [--seconds 20] [--fps 30] [--size 640x480]   (or `make bench`)

A publisher session sends one ``FrameBatch`` per frame (RGB as PNG, depth as 16-bit PNG, both encoded once
before the run, as a camera driver's encoder would hand them over) with congestion control BLOCK, paced by a
monotonic clock; a subscriber session (another Zenoh client of the same router) and the recorder (its own
process, everything under ``bikvil/**`` to MCAP) receive it. Both clients connect to the router, so every frame
crosses it. Reported: frames sent, received and recorded (lost = sent − received; the recorder's count is read
back from its MCAP file), the publish-to-receive latency (median, p99, max, in ms; ``header.stamp`` is the
sender's ``time.time()`` at put, the same clock as the receiver's), and the same run without the recorder, so
the recorder's added latency is the difference. Goal (performance issue): no frame lost, p99 ≤ 5 ms.
Replay: the recording put back through ``bikvil_recorder.replay`` into a callback: at the recorded rate, how late
each message is against its schedule (median, p99, max in ms; tests/test_recorder.py checks only that none is
early), and as fast as possible (messages/s).
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from bikvil_proto import decode, encode
from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
from waiting import wait_for

ROOT = Path(__file__).resolve().parent.parent
KEY = "bikvil/demo/bench_stream/cam0/frames"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def frames(w: int, h: int, n: int = 8) -> list[tuple[bytes, bytes]]:
    """``n`` PNG-encoded RGB-D frames of a textured table with a moving box (compresses like a real scene)."""
    rng = np.random.default_rng(0)
    out = []
    yy, xx = np.mgrid[0:h, 0:w]
    base = (np.stack([xx % 64 * 3, yy % 48 * 4, (xx + yy) % 128], -1)).astype(np.uint8)
    for i in range(n):
        rgb = base.copy()
        x0 = 50 + 20 * i
        rgb[200:300, x0:x0 + 120] = (200, 40, 40)
        rgb = np.clip(rgb.astype(int) + rng.integers(-6, 7, rgb.shape), 0, 255).astype(np.uint8)
        depth = (900 + (yy // 4)).astype(np.uint16)
        depth[200:300, x0:x0 + 120] = 700
        out.append((cv2.imencode(".png", rgb)[1].tobytes(), cv2.imencode(".png", depth)[1].tobytes()))
    return out


def run(port: int, seconds: float, fps: float, w: int, h: int, record_dir: Path | None) -> dict:
    env = dict(os.environ, BIKVIL_LOG_LEVEL="WARNING", BIKVIL_ZENOH_MODE="client",
               BIKVIL_ZENOH_CONNECT=f"tcp/127.0.0.1:{port}")
    rec = None
    cfg = BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
    rx, tx = Bus("bench-rx", cfg, announce=False), Bus("bench-tx", cfg, announce=False)
    if record_dir is not None:
        rec = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", str(record_dir)], env=env,
                               cwd=ROOT)
        wait_for(lambda: any(s == "recorder" for s, _ in rx.alive("recorder", timeout=0.5)), 60, "the recorder",
                 interval=0.05)
    lat: list[float] = []
    seen: set[int] = set()
    probed = threading.Event()
    lock = threading.Lock()

    def on_frame(sample) -> None:
        t = time.time()
        m = decode(sample.payload.to_bytes(), FrameBatch)
        with lock:
            lat.append(t - m.header.stamp)
            if m.demo == "probe":
                probed.set()
            else:
                seen.add(m.first)

    rx.subscribe_raw(KEY, on_frame)
    cam = CameraInfo(width=w, height=h, fx=525.0, fy=525.0, cx=w / 2, cy=h / 2)
    pngs = frames(w, h)
    pub = tx.publisher(KEY, block=True)
    # the subscription must have reached the router before the stream starts: probe until one arrives
    probe = FrameBatch(task="bench_stream", demo="probe", first=0, total=1, fps=fps, camera=cam, objects=[],
                       rgb=[pngs[0][0]], depth=[pngs[0][1]])
    wait_for(lambda: (pub.put(probe), probed.is_set())[1], 30, "the subscriber", interval=0.05)
    with lock:
        lat.clear()
    n = int(seconds * fps)
    t0 = time.monotonic()
    late = 0
    for i in range(n):
        due = t0 + i / fps
        now = time.monotonic()
        if now < due:
            time.sleep(due - now)
        elif now - due > 1.0 / fps:
            late += 1
        rgb, depth = pngs[i % len(pngs)]
        m = FrameBatch(task="bench_stream", demo="cam0", first=i, total=n, fps=fps, camera=cam, objects=[],
                       rgb=[rgb], depth=[depth])
        m.header.stamp = time.time()
        pub.put(encode(m))
    try:
        wait_for(lambda: len(seen) >= n, 10, "the last frames", interval=0.05)
    except RuntimeError:
        pass
    recorded = None
    if rec is not None:
        rec.terminate()
        rec.wait(30)
        from bikvil_recorder.mcapio import read
        recorded = sum(1 for f in sorted(record_dir.glob("*.mcap")) for r in read(f)
                       if r.key == KEY and decode(r.data, FrameBatch).demo != "probe")
    rx.close()
    tx.close()
    ms = sorted(x * 1e3 for x in lat)
    return {"sent": n, "received": len(seen), "recorded": recorded, "late_sends": late,
            "bytes_per_frame": len(encode(probe)),
            "median_ms": statistics.median(ms), "p99_ms": ms[min(len(ms) - 1, int(0.99 * len(ms)))],
            "max_ms": ms[-1]}


def replay_figures(record_dir: Path) -> dict:
    """Lateness (ms) of each replayed message at speed 1 against the recorded schedule; messages/s at speed 0."""
    from bikvil_recorder.mcapio import read, recordings
    from bikvil_recorder.replay import replay, schedule

    late, n, t_fast = [], 0, 0.0
    for f in recordings(record_dir):
        due = [d for d, _ in schedule(read(f), 1.0)]
        stamps: list[float] = []
        t0 = time.monotonic()
        replay(f, lambda k, d: stamps.append(time.monotonic() - t0), speed=1.0)
        late += [1e3 * (s - d) for s, d in zip(stamps, due)]
        t0 = time.monotonic()
        n += replay(f, lambda k, d: None, speed=0)
        t_fast += time.monotonic() - t0
    late.sort()
    return {"median_ms": statistics.median(late), "p99_ms": late[min(len(late) - 1, int(0.99 * len(late)))],
            "max_ms": late[-1], "fast_msgs_per_s": n / t_fast}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--size", default="640x480")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    port = free_port()
    router = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", f"tcp/127.0.0.1:{port}"],
                              env=dict(os.environ, BIKVIL_LOG_LEVEL="WARNING"), cwd=ROOT)
    try:
        def router_up() -> bool:
            try:
                Bus("bench-probe", BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]),
                    announce=False).close()
                return True
            except Exception:
                return False
        wait_for(router_up, 60, "the router", interval=0.05)
        results = {}
        with tempfile.TemporaryDirectory() as d:
            results["with_recorder"] = run(port, a.seconds, a.fps, w, h, Path(d))
            rp = replay_figures(Path(d))
        results["without_recorder"] = run(port, a.seconds, a.fps, w, h, None)
        for label, r in results.items():
            print(f"stream_{label}: {a.size} @ {a.fps:g} fps for {a.seconds:g} s, "
                  f"{r['bytes_per_frame'] / 1e6:.2f} MB/frame: sent {r['sent']}, received {r['received']}, "
                  f"recorded {r['recorded'] if r['recorded'] is not None else '-'}, late sends {r['late_sends']}; "
                  f"latency median {r['median_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, max {r['max_ms']:.2f} ms")
        w_, wo = results["with_recorder"], results["without_recorder"]
        print(f"stream_frames_lost_with_recorder: {w_['sent'] - w_['received']} (recorder missed "
              f"{w_['sent'] - (w_['recorded'] or 0)})")
        print(f"stream_added_latency_p99_by_recorder_ms: {w_['p99_ms'] - wo['p99_ms']:.2f}")
        print(f"replay_lateness_at_recorded_rate: median {rp['median_ms']:.2f} ms, p99 {rp['p99_ms']:.2f} ms, "
              f"max {rp['max_ms']:.2f} ms")
        print(f"replay_as_fast_as_possible: {rp['fast_msgs_per_s']:.0f} msg/s")
    finally:
        router.terminate()
        router.wait(30)


if __name__ == "__main__":
    main()
