"""Shared fixtures: a real Zenoh router process on a free loopback port, and buses joined to it."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 10.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def start_router(port: int, peers: str = "") -> subprocess.Popen:
    env = dict(os.environ, BIKVIL_LOG_LEVEL="WARNING", BIKVIL_INSTANCE=f"router-{port}")
    p = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", f"tcp/127.0.0.1:{port}",
                          "--connect", peers], env=env)
    wait_port(port)
    return p


@pytest.fixture(scope="session")
def router():
    """Endpoint of a router process that lives for the whole test session."""
    port = free_port()
    p = start_router(port)
    yield f"tcp/127.0.0.1:{port}"
    p.terminate()
    p.wait(10)


@pytest.fixture
def bus_env(router, tmp_path):
    """Environment for service processes joined to the test router, with their own data dir."""
    return dict(os.environ, BIKVIL_ZENOH_CONNECT=router, BIKVIL_ZENOH_MODE="peer",
                BIKVIL_DATA_DIR=str(tmp_path / "data"), BIKVIL_LOG_LEVEL="INFO")


@pytest.fixture
def make_bus(router):
    """``make_bus(service)`` → a Bus joined to the test router; closed after the test."""
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    made = []

    def make(service: str = "test", **kw):
        b = Bus(service, BusConfig(mode="peer", connect=[router]), **kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()
