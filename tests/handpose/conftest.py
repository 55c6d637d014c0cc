"""Handpose tests run in the handpose environment (.venv-handpose, mediapipe + numpy<2):

    .venv-handpose/bin/python -m pytest tests/handpose -q

In the main environment every module here skips (``pytest.importorskip("mediapipe")``).
The router: the handpose env has no bikvil_router, so the shared ``router`` fixture is replaced by a Zenoh
session in router mode inside the test process (real routing over TCP loopback).
"""
from __future__ import annotations

import importlib.util
import json
import socket
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parent / "data"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def router():
    """An in-process Zenoh router on a free loopback port (endpoint string)."""
    if importlib.util.find_spec("zenoh") is None:
        pytest.skip("zenoh is not installed here")
    import zenoh

    port = _free_port()
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("router"))
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/rx/max_message_size", str(1 << 30))
    s = zenoh.open(c)
    yield f"tcp/127.0.0.1:{port}"
    s.close()


@pytest.fixture(scope="session")
def fixture_demo():
    """The rendered place-spoon fixture: (FrameBatch, truth npz dict)."""
    import numpy as np

    from bikvil_proto import decode
    from bikvil_proto.perception import FrameBatch

    fb = decode((DATA / "place_spoon_1.frames.msgpack").read_bytes(), FrameBatch)
    with np.load(DATA / "place_spoon_1.truth.npz") as z:
        truth = {k: z[k] for k in z.files}
    return fb, truth


@pytest.fixture(scope="session")
def data_dir():
    """Folder of the handpose test data (rendered frames and their truth)."""
    return DATA
