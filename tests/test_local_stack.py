"""Processes on loopback: router mesh, cross-process exchange, liveliness on kill, `bikvil up` + `bikvil status`."""
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers import free_port, start_router, wait_port

from bikvil_proto import NDArray, Progress, decode
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
from helpers import wait_for

PUBLISHER = r"""
import sys, time, numpy as np
from bikvil_proto import NDArray, Progress, decode
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
bus = Bus("pubproc", BusConfig(mode="peer", connect=[sys.argv[1]]))
pub = bus.publisher("bikvil/test/xproc", block=True)
probe = bus.session.declare_publisher("bikvil/test/xproc")
while not probe.matching_status.matching:   # the sink's subscription has reached this session
    time.sleep(0.02)                        # the poll interval of this wait on a condition
for i in range(20):
    pub.put(Progress(job="x", stage="s", done=i, total=20))
pub.put(NDArray.from_numpy(np.random.default_rng(7).integers(0, 255, 20_000_000, dtype=np.uint8)))
sys.stdin.read()                            # stay until the test has everything and closes our stdin
bus.close()
"""


def test_two_processes_through_router(router, make_bus):
    got = []
    make_bus("sink").subscribe_raw("bikvil/test/xproc", lambda smp: got.append(smp.payload.to_bytes()))
    p = subprocess.Popen([sys.executable, "-c", PUBLISHER, router], stdin=subprocess.PIPE)
    try:
        assert wait_for(lambda: len(got) == 21, timeout=60)
    finally:
        p.stdin.close()
        p.wait(30)
    assert [decode(m, Progress).done for m in got[:20]] == list(range(20))
    expect = np.random.default_rng(7).integers(0, 255, 20_000_000, dtype=np.uint8)
    assert decode(got[20], NDArray).data == expect.tobytes()


def test_two_routers_mesh():
    pa, pb = free_port(), free_port()
    ra = start_router(pa)
    rb = start_router(pb, peers=f"tcp/127.0.0.1:{pa}")
    try:
        a = Bus("a", BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{pa}"]))
        b = Bus("b", BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{pb}"]))
        got = []
        b.subscribe("bikvil/test/mesh", lambda k, m: got.append(m), Progress)
        pub = a.publisher("bikvil/test/mesh")
        # b's subscription crossed both routers and reached THIS publisher (a fresh publisher's first put can
        # precede the mesh's answer to its own interest, so wait on the publisher that puts)
        assert wait_for(lambda: pub._pub.matching_status.matching, timeout=15)
        msg = Progress(job="m", stage="s", done=1, total=1)
        assert wait_for(lambda: got or pub.put(msg), timeout=10, interval=0.2)   # put again until one crosses
        assert wait_for(lambda: {"a", "b", "router"} <= {s for s, _ in a.alive()})
        a.close()
        b.close()
    finally:
        for r in (ra, rb):
            r.terminate()
            r.wait(10)


def test_liveliness_gone_after_kill9(bus_env, make_bus):
    """A killed service's token goes away (how soon is bench_bus's ``liveliness_gone_after_kill9`` figure)."""
    watcher = make_bus("watcher")
    p = subprocess.Popen([sys.executable, "-m", "bikvil_recorder", "--out", bus_env["BIKVIL_DATA_DIR"]],
                         env=dict(bus_env, BIKVIL_INSTANCE="rec-kill"))
    assert wait_for(lambda: ("recorder", "rec-kill") in watcher.alive(), timeout=15)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert wait_for(lambda: ("recorder", "rec-kill") not in watcher.alive(timeout=0.5), timeout=30)


def bikvil(*args, env=None, timeout=60):
    return subprocess.run([sys.executable, "-m", "bikvil_cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def listed(endpoint: str, env) -> set[str]:
    """The services ``bikvil status`` lists for the router at ``endpoint``."""
    r = bikvil("status", "--connect", endpoint, env=env)
    return {line.split()[0] for line in r.stdout.splitlines() if line.strip()}


def live(watcher: Bus) -> set[str]:
    """The services whose liveliness tokens ``watcher`` sees (the condition waited on in-process; the CLI, a
    Python start each call, is asked once the condition holds)."""
    return {s for s, _ in watcher.alive(timeout=1.0)}


def test_up_and_status(tmp_path):
    from bikvil_cli.local import SERVICES, LocalStack, service_command

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, BIKVIL_DATA_DIR=str(tmp_path), BIKVIL_INGEST_PORT=str(free_port()))
    expected = {"router"} | {s for s in SERVICES if service_command(s)}
    up = subprocess.Popen([sys.executable, "-m", "bikvil_cli", "up", "--port", str(port)], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_port(port, 20)
        watcher = Bus("watcher", BusConfig(mode="client", connect=[endpoint]), announce=False)
        try:
            assert wait_for(lambda: expected <= live(watcher), timeout=90, interval=0.5), \
                f"expected {expected}, saw {live(watcher)}"
        finally:
            watcher.close()
        seen = listed(endpoint, env)
        assert expected <= seen, f"bikvil status listed {seen}, expected {expected}"
    finally:
        up.send_signal(signal.SIGINT)
        try:
            out, _ = up.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            up.kill()
            out = up.communicate()[0]
            raise AssertionError(f"`bikvil up` did not stop within 120 s of Ctrl-C; it printed: {out}")
    assert "all stopped" in out
    r = bikvil("status", "--connect", endpoint, "--timeout", "1", env=env)
    assert r.returncode == 1 and "Traceback" not in r.stderr

    # stopping one service shows it gone
    stack = LocalStack(port=free_port(), services=["recorder"], env=env).start()
    try:
        wait_port(stack.port, 20)
        watcher = Bus("watcher", BusConfig(mode="client", connect=[stack.endpoint]), announce=False)
        try:
            assert wait_for(lambda: "recorder" in live(watcher), timeout=30, interval=0.5)
            assert "recorder" in listed(stack.endpoint, env)
            stack.procs["recorder"].kill()
            assert wait_for(lambda: "recorder" not in live(watcher), timeout=10, interval=0.5)
        finally:
            watcher.close()
        seen = listed(stack.endpoint, env)
        assert "recorder" not in seen and "router" in seen, seen
    finally:
        stack.stop()
