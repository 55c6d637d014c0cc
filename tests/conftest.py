"""Shared fixtures: a real Zenoh router process on a free loopback port, and buses joined to it."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import free_port, start_router, wait_port  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[1]


def pytest_collection_modifyitems(config, items):
    """Tests marked ``heavy`` first (stable otherwise): with ``-n 2 --dist loadfile --no-loadscope-reorder``
    (make test) each long file starts at once on a worker and the short ones fill in around it."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)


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
