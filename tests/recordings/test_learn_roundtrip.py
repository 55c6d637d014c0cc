"""Tier 2: two synthetic place-spoon demos uploaded as MCAP recordings (ROS 2 messages) to the whole stack
(`bikvil up`: ingest → tracking + handpose → learner) give the same task model as the same demos uploaded as
bundles. Measured: 2 demos at 320×240, about 3 min per stack on the 2-core machine (make test-slow)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import httpx
import pytest

from bikvil_shared.bundle import open_bundle
from bikvil_shared.bundle_write import BundleWriter
from helpers import free_port, wait_for
from recordings.writers import mcap_file, write_ros2

pytestmark = pytest.mark.slow
W, H, N = 320, 240, 2


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """[(bundle of the task segment, MCAP recording of it, meta)] for N rendered demos."""
    from bikvil_synth.bundle_writer import write_bundle
    from bikvil_synth.world import generate_one
    root = tmp_path_factory.mktemp("rt")
    out = []
    for i in range(N):
        sd = generate_one("place_spoon_1", i, seed=0)
        p = write_bundle(sd, root / "synth", fmt="zip", width=W, height=H, video=False, with_flow=False)
        with open_bundle(p) as b:
            s, e = b.meta.segment
            frames = [(rgb, d) for _i, rgb, d, _m in b.frames(s, e)]
            meta = json.loads(b.store.read("meta.json"))
            K, fps = b.camera.K, b.meta.fps
        cam = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": W, "height": H,
               "depth_scale": 0.001}
        w = BundleWriter(root / f"seg{i}", {k: meta[k] for k in ("task", "demo", "fps", "objects", "hands")}, cam,
                         fmt="zip", rgb_video=False)
        for rgb, d in frames:
            w.add(rgb, d)
        out.append((w.close(), mcap_file(write_ros2(root / f"bag{i}", frames, K, fps, storage="mcap")), meta))
    return out


def _learn(tmp_path, name: str, uploads) -> dict:
    """Start `bikvil up` on fresh data, upload, wait for the model of all N demos; the model JSON."""
    data = tmp_path / name
    port, iport = free_port(), free_port()
    env = dict(os.environ, BIKVIL_DATA_DIR=str(data), BIKVIL_INGEST_PORT=str(iport), BIKVIL_INGEST_HOST="127.0.0.1",
               BIKVIL_ZENOH_CONNECT=f"tcp/127.0.0.1:{port}", BIKVIL_LOG_LEVEL="WARNING")
    p = subprocess.Popen([sys.executable, "-m", "bikvil_cli", "up", "--port", str(port)], env=env,
                         start_new_session=True)
    url = f"http://127.0.0.1:{iport}"

    def up() -> bool:
        try:
            return httpx.get(f"{url}/healthz", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    def model():
        r = httpx.get(f"{url}/v1/tasks/place_spoon_1/model", timeout=10)
        return r.json()["model"] if r.status_code == 200 and r.json()["model"]["n_demos"] == N else None

    try:
        assert wait_for(up, 120, 0.5)
        for filename, data_, fields in uploads:
            r = httpx.post(f"{url}/v1/demos", data={"task": "place_spoon_1", **fields},
                           files={"file": (filename, data_)}, timeout=120)
            assert r.status_code == 201, r.text
        assert wait_for(model, 1500, 5), httpx.get(f"{url}/v1/tasks", timeout=10).text
        return model()
    finally:
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def test_mcap_recordings_learn_the_same_model_as_bundles(demos, tmp_path):
    rec = [(mc.name, mc.read_bytes(), {"objects": ",".join(f"{o['name']}:{o['category']}" for o in meta["objects"]),
                                       "hands": ",".join(meta["hands"]), "start": "0", "end": "1000"})
           for _bz, mc, meta in demos]
    bun = [(bz.name, bz.read_bytes(), {}) for bz, _mc, _meta in demos]
    m_rec, m_bun = _learn(tmp_path, "rec", rec), _learn(tmp_path, "bun", bun)
    for m in (m_rec, m_bun):
        m.pop("header")             # the time it was learned
        m.pop("demos")              # ingest names demos by the uploaded file's sha256
    assert m_rec["edges"] and m_rec["n_demos"] == N
    assert m_rec == m_bun
