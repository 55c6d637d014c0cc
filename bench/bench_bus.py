"""Throughput and latency of 64 B and 1 MB messages through a router process on loopback.

Run: .venv/bin/python bench/bench_bus.py   (or `make bench`)
Latency: ping-pong between two sessions (both joined to the router), one-way = round trip / 2.
Throughput: one publisher (congestion control BLOCK) → one subscriber, messages/s and MB/s.
Liveliness: a recorder process killed with SIGKILL; seconds until its token is gone for a watcher
(tests/test_local_stack.py checks that it goes, not how soon).
"""
from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def latency(a: Bus, b: Bus, size: int, n: int, label: str) -> list[float]:
    pong = threading.Event()
    ping, pong_key = f"bikvil/bench/ping/{label}", f"bikvil/bench/pong/{label}"
    b.subscribe_raw(ping, lambda s: b.put(pong_key, s.payload.to_bytes()))
    a.subscribe_raw(pong_key, lambda s: pong.set())
    time.sleep(0.5)
    payload = os.urandom(size)
    rtts = []
    for _ in range(n):
        pong.clear()
        t0 = time.perf_counter()
        a.put(ping, payload)
        if not pong.wait(5):
            raise RuntimeError("no pong within 5 s")
        rtts.append(time.perf_counter() - t0)
    return rtts


def throughput(a: Bus, b: Bus, size: int, n: int, key: str) -> float:
    got = [0]
    done = threading.Event()

    def on(s):
        got[0] += 1
        if got[0] == n:
            done.set()

    b.subscribe_raw(key, on)
    time.sleep(0.5)
    pub = a.publisher(key, block=True)
    payload = os.urandom(size)
    t0 = time.perf_counter()
    for _ in range(n):
        pub.put(payload)
    if not done.wait(120):
        raise RuntimeError(f"only {got[0]} of {n} messages arrived")
    return n / (time.perf_counter() - t0)


def liveliness_gone_after_kill9(bus: Bus, port: int, runs: int = 3) -> list[float]:
    """Seconds from SIGKILL of a recorder process to its token's absence in ``bus.alive()``, ``runs`` times."""
    env = dict(os.environ, BIKVIL_LOG_LEVEL="WARNING", BIKVIL_ZENOH_MODE="client",
               BIKVIL_ZENOH_CONNECT=f"tcp/127.0.0.1:{port}")
    out = []
    for k in range(runs):
        name = f"bench-kill-{k}"
        with tempfile.TemporaryDirectory() as d:
            p = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--key", "bikvil/bench/none", "--out", d],
                                 env=dict(env, BIKVIL_INSTANCE=name))
            out.append(_killed(bus, p, name))
    return out


def _killed(bus: Bus, p: subprocess.Popen, name: str) -> float:
    """Seconds from SIGKILL of ``p`` (once its token ``recorder/<name>`` is seen) until the token is gone."""
    end = time.monotonic() + 60
    while ("recorder", name) not in bus.alive("recorder", timeout=0.5):
        if time.monotonic() > end:
            raise RuntimeError("the recorder did not come up")
    p.kill()
    t0 = time.monotonic()
    p.wait()
    while ("recorder", name) in bus.alive("recorder", timeout=0.5):
        if time.monotonic() - t0 > 60:
            raise RuntimeError("the token stayed for 60 s")
    return time.monotonic() - t0


def main() -> None:
    port = free_port()
    router = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", f"tcp/127.0.0.1:{port}"],
                              env=dict(os.environ, BIKVIL_LOG_LEVEL="WARNING"))
    time.sleep(1.5)
    # clients: every message really goes through the router (peers would connect directly)
    cfg = BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
    a, b = Bus("bench-a", cfg), Bus("bench-b", cfg)
    try:
        for size, label, n_lat, n_thr in ((64, "64B", 2000, 50000), (1 << 20, "1MB", 200, 500)):
            rtts = latency(a, b, size, n_lat, label)
            med = statistics.median(rtts) / 2 * 1e6
            p99 = sorted(rtts)[int(0.99 * len(rtts))] / 2 * 1e6
            rate = throughput(a, b, size, n_thr, f"bikvil/bench/thr/{label}")
            print(f"bus_latency_{label}_median: {med:.0f} us")
            print(f"bus_latency_{label}_p99: {p99:.0f} us")
            print(f"bus_throughput_{label}: {rate:.0f} msg/s")
            print(f"bus_throughput_{label}_bytes: {rate * size / 1e6:.1f} MB/s")
        gone = liveliness_gone_after_kill9(a, port)
        print(f"liveliness_gone_after_kill9_median: {statistics.median(gone):.2f} s")
        print(f"liveliness_gone_after_kill9_max: {max(gone):.2f} s")
    finally:
        a.close()
        b.close()
        router.terminate()
        router.wait(10)


if __name__ == "__main__":
    main()
