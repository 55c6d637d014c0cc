"""Faults with plain processes on loopback (no Docker): router restart, kill -9 of tracking / learner mid-job.

The router-restart test measures how long Bus sessions (clients and peers) need after the router comes
back until publish/subscribe works again; the deployment promise is < 5 s.
"""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import free_port, start_router

from bikvil_proto import Progress
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
from helpers import wait_for

#: the deployment promise: services work again this long after the router is back
RECONNECT_LIMIT_S = 5.0


def _stop(p: subprocess.Popen, sig=signal.SIGTERM) -> None:
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def _pubsub_recovers(pub: Bus, sub_got: list, key: str, limit: float) -> float:
    """Publish a fresh message every 50 ms until the subscriber has one; seconds taken (inf if never)."""
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < limit + 5.0:
        n += 1
        pub.put(key, Progress(job="after", stage="restart", done=n, total=0))
        if any(m.job == "after" for m in sub_got):
            return time.monotonic() - t0
        time.sleep(0.05)
    return float("inf")


@pytest.mark.parametrize("mode", ["client", "peer"])
@pytest.mark.timeout(60)
def test_router_restart_services_reconnect(mode):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = start_router(port)
    a = b = None
    try:
        a = Bus("fault-a", BusConfig(mode=mode, connect=[endpoint]))
        b = Bus("fault-b", BusConfig(mode=mode, connect=[endpoint]))
        got: list[Progress] = []
        key = "bikvil/test/faults/restart"
        b.subscribe(key, lambda k, m: got.append(m), Progress)
        time.sleep(0.5)
        a.put(key, Progress(job="before", stage="s", done=1, total=1))
        assert wait_for(lambda: got, timeout=5), "pub/sub does not work before the restart"

        router.send_signal(signal.SIGKILL)             # the harshest router failure
        router.wait(10)
        time.sleep(1.0)                                # the sessions notice the loss
        router = start_router(port)                    # returns once the port listens again
        t_back = time.monotonic()
        took = _pubsub_recovers(a, got, key, RECONNECT_LIMIT_S)
        # peers may also talk directly; what proves they rejoined the router is a fresh client of the
        # new router seeing both liveliness tokens (which is also what the health checks look at)
        probe = Bus("fault-probe", BusConfig(mode="client", connect=[endpoint]), announce=False)
        try:
            seen = wait_for(lambda: {"fault-a", "fault-b"} <= {s for s, _ in probe.alive(timeout=0.5)},
                            timeout=RECONNECT_LIMIT_S + 5, interval=0.05)
        finally:
            probe.close()
        rejoined = time.monotonic() - t_back
        print(f"router restart ({mode}): pub/sub again after {took:.2f} s, both rejoined the router "
              f"after {rejoined:.2f} s")
        assert took < RECONNECT_LIMIT_S, f"{mode} pub/sub needed {took:.1f} s after the router came back"
        assert seen and rejoined < RECONNECT_LIMIT_S, \
            f"{mode} sessions rejoined the router after {rejoined:.1f} s (limit {RECONNECT_LIMIT_S} s)"
    finally:
        for bus in (a, b):
            if bus is not None:
                bus.close()
        _stop(router)
