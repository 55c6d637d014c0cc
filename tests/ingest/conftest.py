"""Fixtures for ingest: tiny demo bundles and trajectories made here, and a real ingest server process."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile

import cv2
import httpx
import numpy as np
import pytest

from bikvil_shared import trajectory
from helpers import free_port, wait_http


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def bundle_files(n: int = 4, w: int = 64, h: int = 48, hands: bool = True, masks: bool = True, seed: int = 0,
                 task: str = "pour", demo: str = "d0") -> dict[str, bytes]:
    """The files of a small valid bundle: a box (object 1) moving right in front of a flat table."""
    rng = np.random.default_rng(seed)
    files = {
        "meta.json": json.dumps({"task": task, "demo": demo, "fps": 10.0,
                                 "objects": [{"name": "cup", "category": "cup"}],
                                 "hands": ["right_hand"] if hands else []}).encode(),
        "camera.json": json.dumps({"fx": 60.0, "fy": 60.0, "cx": (w - 1) / 2, "cy": (h - 1) / 2,
                                   "width": w, "height": h, "depth_scale": 0.001}).encode(),
    }
    for i in range(n):
        rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        depth = np.full((h, w), 800, np.uint16)
        m = np.zeros((h, w), np.uint8)
        m[10:20, 5 + i * 2:15 + i * 2] = 1
        depth[m == 1] = 700
        files[f"rgb/{i:06d}.png"] = _png(rgb)
        files[f"depth/{i:06d}.png"] = _png(depth)
        if masks:
            files[f"masks/{i:06d}.png"] = _png(m)
    if hands:
        kp = rng.normal(0, 0.05, (n, 21, 3)).astype(np.float32) + np.array([0, 0, 0.6], np.float32)
        buf = io.BytesIO()
        np.savez(buf, right_hand=kp)
        files["hands.npz"] = buf.getvalue()
    return files


def zip_bytes(files: dict[str, bytes], compression=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for k, v in files.items():
            info = zipfile.ZipInfo(k, date_time=(2024, 1, 1, 0, 0, 0))  # deterministic bytes
            info.compress_type = compression
            z.writestr(info, v)
    return buf.getvalue()


def traj_demo(task: str = "pour", demo: str = "t0", T: int = 5, seed: int = 0) -> trajectory.Demo:
    rng = np.random.default_rng(seed)
    return trajectory.Demo(task=task, demo=demo, time=np.arange(T) / 10.0,
                           points={"cup": rng.normal(0, 0.1, (T, 6, 3)).astype(np.float32)},
                           hands={"left_hand": rng.normal(0, 0.1, (T, 21, 3)).astype(np.float32)},
                           categories={"cup": "cup"})


@pytest.fixture
def make_bundle():
    """``make_bundle(**kw) -> zip bytes`` of a valid small bundle (see bundle_files)."""
    return lambda **kw: zip_bytes(bundle_files(**kw))


@pytest.fixture
def bundle_parts():
    return bundle_files


@pytest.fixture
def zipper():
    return zip_bytes


@pytest.fixture
def make_traj():
    """``make_traj(**kw) -> npz bytes`` of a valid trajectory."""
    return lambda **kw: trajectory.to_bytes(traj_demo(**kw))


@pytest.fixture
def traj_obj():
    return traj_demo


class IngestProcess:
    """``python -m bikvil_ingest`` as a child process on a free port."""

    def __init__(self, env: dict[str, str], **settings: str):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = dict(env, BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_INGEST_PORT=str(self.port),
                        BIKVIL_LOG_LEVEL="WARNING", **settings)
        self.proc: subprocess.Popen | None = None

    def start(self) -> "IngestProcess":
        self.proc = subprocess.Popen([sys.executable, "-m", "bikvil_ingest"], env=self.env)
        wait_http(self.url, self.proc, 30)
        return self

    def env_path(self):
        from pathlib import Path
        return Path(self.env["BIKVIL_DATA_DIR"])

    def stop(self) -> int:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                return self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                return self.proc.wait(5)
        return self.proc.returncode if self.proc else 0

    def upload(self, data: bytes, task: str | None = "pour", filename: str = "demo.zip", token: str | None = None):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        form = {"task": task} if task is not None else {}
        return httpx.post(f"{self.url}/v1/demos", data=form, files={"file": (filename, data)}, headers=headers,
                          timeout=30)


@pytest.fixture
def ingest_server(bus_env):
    """``ingest_server(**env)`` starts a real ingest process joined to the test router; stopped afterwards."""
    made: list[IngestProcess] = []

    def start(**settings: str) -> IngestProcess:
        p = IngestProcess(bus_env, **settings).start()
        made.append(p)
        return p

    yield start
    for p in made:
        p.stop()


@pytest.fixture
def data_env(bus_env):
    return bus_env


os.environ.setdefault("BIKVIL_LOG_LEVEL", "WARNING")
