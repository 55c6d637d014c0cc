"""Upload latency/throughput of demo bundles and how fast ingest sends their frames to perception.

Run: .venv/bin/python bench/bench_ingest.py [N_BUNDLES] [N_FRAMES]   (or `make bench`)

Starts a router and ``python -m bikvil_ingest`` on free loopback ports with a temporary data dir, makes
N distinct 640×480 bundles (noise RGB PNGs — the worst case for PNG size — and 16-bit depth) and uploads them
over HTTP one after the other. Figures: upload latency (POST until the 201 answer: validation + hashing +
durable storage), upload throughput, and frame publishing (first upload → all frames of all bundles received
as FrameBatch by a subscriber on the bus).
"""
from __future__ import annotations

import io
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import zipfile

import cv2
import httpx
import numpy as np

from bikvil_proto.perception import FrameBatch
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"ingest exited with {proc.returncode}")
        try:
            if httpx.get(url, timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise TimeoutError(url)


def make_bundle(seed: int, n: int, w: int = 640, h: int = 480) -> bytes:
    rng = np.random.default_rng(seed)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr("meta.json", json.dumps({"task": "bench", "demo": f"b{seed}", "fps": 15.0,
                                            "objects": [{"name": "cup", "category": "cup"}]}))
        z.writestr("camera.json", json.dumps({"fx": 610.0, "fy": 610.0, "cx": 319.5, "cy": 239.5, "width": w,
                                              "height": h, "depth_scale": 0.001}))
        base = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        for i in range(n):
            rgb = np.roll(base, 3 * i, axis=1)
            depth = (700 + 100 * np.sin(np.arange(w) / 50.0 + i)[None, :] + np.zeros((h, 1))).astype(np.uint16)
            mask = np.zeros((h, w), np.uint8)
            mask[200:280, 100 + 5 * i:200 + 5 * i] = 1
            z.writestr(f"rgb/{i:06d}.png", cv2.imencode(".png", rgb)[1].tobytes())
            z.writestr(f"depth/{i:06d}.png", cv2.imencode(".png", depth)[1].tobytes())
            z.writestr(f"masks/{i:06d}.png", cv2.imencode(".png", mask)[1].tobytes())
    return buf.getvalue()


def main() -> int:
    n_bundles = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    n_frames = int(sys.argv[2]) if len(sys.argv) > 2 else 30
    bundles = [make_bundle(i, n_frames) for i in range(n_bundles)]
    size_mb = sum(len(b) for b in bundles) / 1e6
    zport, hport = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, BIKVIL_LOG_LEVEL="WARNING", BIKVIL_DATA_DIR=tmp, BIKVIL_ZENOH_CONNECT=endpoint,
                   BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_INGEST_PORT=str(hport))
        router = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", endpoint], env=env)
        ingest = None
        bus = None
        try:
            time.sleep(1.0)
            ingest = subprocess.Popen([sys.executable, "-m", "bikvil_ingest"], env=env)
            url = f"http://127.0.0.1:{hport}"
            wait_http(f"{url}/healthz", ingest)
            bus = Bus("bench-ingest", BusConfig(mode="peer", connect=[endpoint]))
            got, done = [0], threading.Event()
            total = n_bundles * n_frames

            def on(key, fb):
                got[0] += len(fb.rgb)
                if got[0] >= total:
                    done.set()

            bus.subscribe("bikvil/demo/bench/*/frames", on, FrameBatch)
            time.sleep(0.5)
            lat = []
            t0 = time.perf_counter()
            with httpx.Client(timeout=300) as c:
                for i, data in enumerate(bundles):
                    t = time.perf_counter()
                    r = c.post(f"{url}/v1/demos", data={"task": "bench"}, files={"file": (f"b{i}.zip", data)})
                    lat.append(time.perf_counter() - t)
                    if r.status_code != 201:
                        raise RuntimeError(f"upload {i}: {r.status_code} {r.text}")
            t_up = time.perf_counter() - t0
            if not done.wait(600):
                raise RuntimeError(f"only {got[0]} of {total} frames arrived")
            t_all = time.perf_counter() - t0
            dup = time.perf_counter()
            httpx.post(f"{url}/v1/demos", data={"task": "bench"}, files={"file": ("b0.zip", bundles[0])}, timeout=300)
            t_dup = time.perf_counter() - dup
        finally:
            if bus:
                bus.close()
            for p in (ingest, router):
                if p and p.poll() is None:
                    p.terminate()
                    p.wait(20)
    print(f"ingest_bundle_size: {size_mb / n_bundles:.1f} MB ({n_frames} frames 640x480 PNG)")
    print(f"ingest_upload_latency_median: {statistics.median(lat) * 1000:.0f} ms")
    print(f"ingest_upload_latency_max: {max(lat) * 1000:.0f} ms")
    print(f"ingest_upload_throughput: {size_mb / t_up:.1f} MB/s")
    print(f"ingest_duplicate_upload_latency: {t_dup * 1000:.0f} ms")
    print(f"ingest_frames_published: {total / t_all:.1f} frames/s (640x480, upload to last FrameBatch received)")
    print(f"ingest_upload_to_frames_time: {t_all:.2f} s for {n_bundles} bundles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
