"""A bundle made by the synthetic renderer (rgb.mp4, depth.mkv, masks, hands.npz) through a real ingest."""
from __future__ import annotations

import threading

import cv2
import httpx
import numpy as np
import pytest

from bikvil_proto import NDArray
from bikvil_proto.demo import DemoTrajectory
from bikvil_proto.perception import FrameBatch, ObjectTracks
from bikvil_shared import topics
from helpers import wait_for

import bikvil_synth.render  # noqa: F401


@pytest.fixture(scope="module")
def synth_bundle(tmp_path_factory):
    from bikvil_synth.bundle_writer import write_bundle
    from bikvil_synth.world import generate_one

    out = tmp_path_factory.mktemp("synth")
    sd = generate_one("place_spoon_1", 0, seed=0)
    path = write_bundle(sd, out, fmt="zip", width=160, height=120, video=True, hands_npz=True, with_flow=False)
    with np.load(out / f"{sd.demo}.truth.npz") as z:
        truth = {k: z[k] for k in z.files}
    return path, truth


def test_rendered_bundle_end_to_end(ingest_server, make_bus, synth_bundle):
    path, truth = synth_bundle
    bus = make_bus("test-synth")
    got, lock = [], threading.Lock()

    def on(key, msg):
        with lock:
            got.append(msg)

    bus.subscribe(topics.DEMO_FRAMES.all(task="place_spoon_1"), on)
    bus.subscribe(topics.DEMO_TRAJECTORY.all(task="place_spoon_1"), on)
    srv = ingest_server(BIKVIL_INGEST_FRAME_STEP="2")
    r = srv.upload(path.read_bytes(), task="place_spoon_1", filename=path.name)
    assert r.status_code == 201, r.text
    demo = r.json()["id"]
    start, end = (int(x) for x in truth["segment"])
    n = len(range(0, end - start, 2))
    assert wait_for(lambda: sum(len(m.rgb) for m in got if isinstance(m, FrameBatch)) == n, 60)
    fb = min((m for m in got if isinstance(m, FrameBatch)), key=lambda m: m.first)
    assert fb.objects == ["spoon", "plate"] and fb.hands_given and len(fb.masks) == len(fb.rgb)
    assert abs(fb.fps - truth_fps(truth) / 2) < 1e-9
    depth = cv2.imdecode(np.frombuffer(fb.depth[0], np.uint8), cv2.IMREAD_UNCHANGED)
    assert depth.shape == (120, 160) and 300 < np.median(depth[depth > 0]) < 1500  # millimetres on the table
    # tracking answers with the true points → the trajectory carries them and the bundle's hands
    idx = np.arange(start, end, 2)
    pts = {k[len("points_cam/"):]: NDArray.from_numpy(v[idx]) for k, v in truth.items() if k.startswith("points_cam/")}
    bus.put(topics.DEMO_OBJECTS.key(task="place_spoon_1", demo=demo),
            ObjectTracks(task="place_spoon_1", demo=demo, time=NDArray.from_numpy((idx - start) / truth_fps(truth)),
                         points=pts))
    assert wait_for(lambda: any(isinstance(m, DemoTrajectory) for m in got), 20)
    traj = next(m for m in got if isinstance(m, DemoTrajectory))
    for h in ("left_hand", "right_hand"):
        np.testing.assert_allclose(traj.hands[h].to_numpy(), truth[f"hands_cam/{h}"][idx], atol=1e-6)
    assert traj.categories == {"spoon": "spoon", "plate": "plate"}
    assert httpx.get(f"{srv.url}/v1/demos/{demo}").json()["stage"] == "trajectory"


def truth_fps(truth) -> float:
    import json
    return float(json.loads(str(truth["meta"]))["fps"])
