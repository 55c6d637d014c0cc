"""Ingest on the real bus: frames out to perception, results in, trajectory out, status, model, restarts,
and the Zenoh upload queryable."""
from __future__ import annotations

import threading

import cv2
import httpx
import numpy as np

from bikvil_proto import Ack, ErrorReply, Header, NDArray, Progress
from bikvil_proto.demo import DemoStatus, DemoTrajectory, DemoUpload
from bikvil_proto.model import Coordination, TaskModel, TaskModelUpdate
from bikvil_proto.perception import FrameBatch, HandTracks, ObjectTracks
from bikvil_shared import topics
from helpers import wait_for


class Collector:
    def __init__(self):
        self.items, self.lock = [], threading.Lock()

    def __call__(self, key, msg):
        with self.lock:
            self.items.append((key, msg))

    def of(self, cls):
        with self.lock:
            return [m for _k, m in self.items if isinstance(m, cls)]


def _tracks(task, demo, T, fps):
    t = np.arange(T) / fps
    pts = np.random.default_rng(0).normal(0, 0.05, (T, 8, 3)).astype(np.float32) + [0, 0, 0.7]
    return ObjectTracks(task=task, demo=demo, time=NDArray.from_numpy(t), points={"cup": NDArray.from_numpy(pts)},
                        canonical={"cup": NDArray.from_numpy(pts[0])}, categories={"cup": "cup"})


def test_bundle_through_pipeline_and_restart(ingest_server, make_bus, make_bundle):
    bus = make_bus("test-perception")
    got = Collector()
    bus.subscribe(topics.DEMO_FRAMES, got)
    bus.subscribe(topics.DEMO_TRAJECTORY, got)
    bus.subscribe(topics.DEMO_STATUS, got)
    srv = ingest_server(BIKVIL_INGEST_BATCH_FRAMES="3", BIKVIL_INGEST_MAX_WIDTH="32")
    # 1) a bundle without hand keypoints: waits for tracking and handpose
    r = srv.upload(make_bundle(n=7, hands=False, seed=5))
    assert r.status_code == 201, r.text
    demo = r.json()["id"]
    assert wait_for(lambda: sum(len(f.rgb) for f in got.of(FrameBatch)) == 7, 20)
    fbs = sorted(got.of(FrameBatch), key=lambda f: f.first)
    assert [f.first for f in fbs] == [0, 3, 6] and all(f.total == 7 for f in fbs)
    assert fbs[0].camera.width == 32 and fbs[0].camera.height == 24 and abs(fbs[0].camera.fx - 30.0) < 1e-9
    assert fbs[0].objects == ["cup"] and fbs[0].hands_given is False and len(fbs[0].masks) == 3
    depth = cv2.imdecode(np.frombuffer(fbs[0].depth[0], np.uint8), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (24, 32) and set(np.unique(depth)) <= {700, 800}
    assert httpx.get(f"{srv.url}/v1/demos/{demo}").json()["stage"] == "tracking"
    # tracking answers; handpose not yet → stage handpose
    bus.put(topics.DEMO_OBJECTS.key(task="pour", demo=demo), _tracks("pour", demo, 7, fbs[0].fps))
    assert wait_for(lambda: httpx.get(f"{srv.url}/v1/demos/{demo}").json()["stage"] == "handpose", 10)
    # restart while waiting for handpose: tracking's result is kept
    srv.stop()
    got.items.clear()
    srv3 = ingest_server(BIKVIL_INGEST_BATCH_FRAMES="3", BIKVIL_INGEST_MAX_WIDTH="32",
                         BIKVIL_DATA_DIR=srv.env["BIKVIL_DATA_DIR"])
    j = httpx.get(f"{srv3.url}/v1/demos/{demo}").json()  # ... the old one still has the demo
    assert j["stage"] == "handpose" and "tracking" in j["stages_done"]
    assert wait_for(lambda: sum(len(f.rgb) for f in got.of(FrameBatch)) == 7, 20)  # re-published on start
    hands = np.full((7, 21, 3), np.nan, np.float32)
    hands[2:] = np.random.default_rng(1).normal(0, 0.03, (5, 21, 3)) + [0.1, 0, 0.6]
    bus.put(topics.DEMO_HANDS.key(task="pour", demo=demo),
            HandTracks(task="pour", demo=demo, time=NDArray.from_numpy(np.arange(7) / fbs[0].fps),
                       hands={"right_hand": NDArray.from_numpy(hands)}))
    assert wait_for(lambda: got.of(DemoTrajectory), 10)
    traj = got.of(DemoTrajectory)[-1]
    assert traj.demo == demo and traj.task == "pour"
    assert traj.points["cup"].to_numpy().shape == (7, 8, 3)
    np.testing.assert_allclose(traj.hands["right_hand"].to_numpy(), hands, equal_nan=True)
    assert traj.categories == {"cup": "cup"}
    assert wait_for(lambda: any(s.stage == "trajectory" for s in got.of(DemoStatus)), 5)
    # the learner publishes a model that used this demo → learned; GET model returns it
    model = TaskModel(task="pour", n_demos=1, objects=[], edges=[],
                      coordination=Coordination(strategy="uncoordinated_unimanual"), demos=[demo])
    bus.put(topics.TASK_MODEL.key(task="pour"), TaskModelUpdate(model=model, revision=3,
                                                                  header=Header(source="learner-test")))
    assert wait_for(lambda: httpx.get(f"{srv3.url}/v1/demos/{demo}").json()["stage"] == "learned", 10)
    m = httpx.get(f"{srv3.url}/v1/tasks/pour/model").json()
    assert m["revision"] == 3 and m["model"]["demos"] == [demo]
    assert httpx.get(f"{srv3.url}/v1/tasks/nothing/model").status_code == 404
    assert [t["model_revision"] for t in httpx.get(f"{srv3.url}/v1/tasks").json() if t["task"] == "pour"] == [3]
    # results and model survive a restart
    srv3.stop()
    srv4 = ingest_server(BIKVIL_DATA_DIR=srv.env["BIKVIL_DATA_DIR"])
    assert httpx.get(f"{srv4.url}/v1/demos/{demo}").json()["stage"] == "learned"
    assert httpx.get(f"{srv4.url}/v1/tasks/pour/model").json()["revision"] == 3


def test_bundle_hands_pass_through_and_trajectory_upload(ingest_server, make_bus, make_bundle, make_traj,
                                                         bundle_parts):
    bus = make_bus("test-perception2")
    got = Collector()
    bus.subscribe("bikvil/demo/*/*/**", got)
    srv = ingest_server()
    r = srv.upload(make_bundle(n=5, hands=True, seed=9))
    demo = r.json()["id"]
    assert wait_for(lambda: sum(len(f.rgb) for f in got.of(FrameBatch)) == 5, 20)
    assert all(f.hands_given for f in got.of(FrameBatch))
    assert got.of(HandTracks) and got.of(HandTracks)[0].demo == demo
    assert httpx.get(f"{srv.url}/v1/demos/{demo}").json()["stage"] == "tracking"
    bus.put(topics.DEMO_OBJECTS.key(task="pour", demo=demo), _tracks("pour", demo, 5, 10.0))
    assert wait_for(lambda: got.of(DemoTrajectory), 10)
    kp = np.load(__import__("io").BytesIO(bundle_parts(n=5, seed=9)["hands.npz"]))["right_hand"]
    np.testing.assert_allclose(got.of(DemoTrajectory)[0].hands["right_hand"].to_numpy(), kp, atol=1e-6)
    # tracking gives up on a demo → failed with its reason; republish sends it again
    r = srv.upload(make_bundle(n=3, hands=True, seed=10))
    bad = r.json()["id"]
    assert wait_for(lambda: httpx.get(f"{srv.url}/v1/demos/{bad}").json()["stage"] == "tracking", 10)
    n_before = len(got.of(FrameBatch))
    bus.put(topics.DEMO_STATUS.key(task="pour", demo=bad), DemoStatus.failure("pour", bad, "tracking", "no object found"))
    assert wait_for(lambda: httpx.get(f"{srv.url}/v1/demos/{bad}").json()["stage"] == "failed", 10)
    assert "tracking failed: no object found" in httpx.get(f"{srv.url}/v1/demos/{bad}").json()["messages"][-1]
    assert httpx.post(f"{srv.url}/v1/demos/{bad}/republish").status_code == 200
    assert wait_for(lambda: len(got.of(FrameBatch)) > n_before, 10)
    assert wait_for(lambda: httpx.get(f"{srv.url}/v1/demos/{bad}").json()["stage"] == "tracking", 10)
    # a trajectory npz goes straight to the learner
    r = srv.upload(make_traj(seed=4), filename="t.npz")
    tid = r.json()["id"]
    assert r.json()["kind"] == "trajectory"
    assert wait_for(lambda: any(t.demo == tid for t in got.of(DemoTrajectory)), 10)
    assert httpx.get(f"{srv.url}/v1/demos/{tid}").json()["stage"] == "trajectory"


def test_upload_over_zenoh(ingest_server, make_bus, make_bundle):
    bus = make_bus("test-uploader")
    ingest_server(BIKVIL_INGEST_TOKEN="tok", BIKVIL_INGEST_REPUBLISH_ON_START="0")
    data = make_bundle(seed=11)
    assert wait_for(lambda: bus.alive("ingest"), 10)
    rep = bus.request(topics.INGEST_UPLOAD, DemoUpload(task="pour", filename="z.zip", data=data, token="tok"),
                      timeout=20)
    assert isinstance(rep, Ack) and rep.detail["demo"] and rep.detail["sha256"] and not rep.detail["duplicate"]
    again = bus.request(topics.INGEST_UPLOAD, DemoUpload(task="pour", filename="z.zip", data=data, token="tok"),
                        timeout=20)
    assert again.detail["demo"] == rep.detail["demo"] and again.detail["duplicate"] is True
    bad = bus.request(topics.INGEST_UPLOAD, DemoUpload(task="pour", filename="z.zip", data=data, token="no"),
                      timeout=20)
    assert isinstance(bad, ErrorReply) and bad.code == "unauthorized"
    bad = bus.request(topics.INGEST_UPLOAD, DemoUpload(task="pour", filename="z.zip", data=b"junk", token="tok"),
                      timeout=20)
    assert isinstance(bad, ErrorReply) and "neither a zip" in bad.message
    bad = bus.request(topics.INGEST_UPLOAD, Ack(message="wrong type"), timeout=20)
    assert isinstance(bad, ErrorReply)
