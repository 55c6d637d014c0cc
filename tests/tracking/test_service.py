"""The tracking adapter on a real router: frames in, ObjectTracks out; bad frames; two replicas sharing demos."""
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from bikvil_proto.common import Progress
from bikvil_proto.demo import DemoStatus
from bikvil_proto.common import NDArray
from bikvil_proto.perception import HandTracks, ObjectTracks
from bikvil_shared import topics
from bikvil_tracking.frames import encode_frames
from bikvil_tracking.service import TrackingService
from bikvil_tracking.settings import TrackingSettings
from bikvil_tracking.sharing import owner, share_key
from helpers import wait_for, wait_subscribed
from scene import two_box_demo


class Collector:
    def __init__(self, bus):
        self.tracks: list[ObjectTracks] = []
        self.progress: list[Progress] = []
        self.failed: list[DemoStatus] = []
        self.cv = threading.Condition()
        bus.subscribe(topics.DEMO_OBJECTS, self._on)
        bus.subscribe(topics.PROGRESS.all(service="tracking"), self._on)
        bus.subscribe(topics.DEMO_STATUS, self._on)

    def _on(self, key, msg):
        with self.cv:
            if isinstance(msg, DemoStatus):
                self.failed.append(msg)
            else:
                (self.tracks if isinstance(msg, ObjectTracks) else self.progress).append(msg)
            self.cv.notify_all()

    def wait(self, pred, timeout=60.0):
        end = time.time() + timeout
        with self.cv:
            while not pred():
                left = end - time.time()
                if left <= 0:
                    return False
                self.cv.wait(left)
            return True


def publish(bus, f, batch=3):
    for first in range(0, f.T, batch):
        bus.put(topics.DEMO_FRAMES.key(task=f.task, demo=f.demo), encode_frames(f, first, min(batch, f.T - first)))


def test_frames_in_object_tracks_out_and_bad_frames_refused(make_bus, tmp_path):
    svc_bus, client = make_bus("tracking"), make_bus("client")
    svc = TrackingService(svc_bus, TrackingSettings(hands_wait_s=0), root=tmp_path).start()   # no handpose here
    got = Collector(client)
    for key in (topics.DEMO_OBJECTS.key(task="t", demo="d0"), topics.DEMO_STATUS.key(task="t", demo="d0")):
        assert wait_subscribed(svc_bus, str(key))          # the client hears what the service says
    assert wait_subscribed(client, str(topics.DEMO_FRAMES.key(task="t", demo="d0")))   # and the service hears it
    try:
        bad = encode_frames(two_box_demo(T=3, W=64, H=48, demo="bad")[0], 0, 3)
        bad.depth[1] = b"garbage"
        client.put(topics.DEMO_FRAMES.key(task="t", demo="bad"), bad)
        assert got.wait(lambda: got.failed, 20)
        fail = got.failed[0]
        assert (fail.task, fail.demo, fail.stage, fail.service) == ("t", "bad", "failed", "tracking")
        assert "frame 1: depth is not a decodable" in fail.message
        f, _ = two_box_demo(T=7, W=96, H=72, demo="good")
        publish(client, f)
        assert got.wait(lambda: got.tracks, 60), "no ObjectTracks"
        tr = got.tracks[0]
        assert (tr.task, tr.demo) == ("t", "good") and tr.header.source == svc_bus.instance
        assert tr.points["cup"].shape == [7, 300, 3] and tr.valid["plate"].to_numpy().mean() > 0.9
        assert np.isfinite(tr.points["cup"].to_numpy()).all()
        assert got.wait(lambda: any(p.job == "good" and p.stage == "done" for p in got.progress), 10)
        assert any(p.stage == "flow" for p in got.progress)
        assert (tmp_path / "tracking" / "canonical" / "t" / "cup.npz").is_file()
    finally:
        svc.stop()


def test_two_replicas_share_demos_without_doing_one_twice(bus_env, make_bus):
    names = ["trk-a", "trk-b"]
    # pick demos so that each replica owns two (the test then proves the split, not luck)
    demos, per = [], {n: 0 for n in names}
    for i in range(40):
        task = f"share{i}"
        o = owner(share_key(task, "d0"), names)
        if per[o] < 2:
            per[o] += 1
            demos.append((task, o))
        if len(demos) == 4:
            break
    client = make_bus("client")
    got = Collector(client)
    procs = [subprocess.Popen([sys.executable, "-m", "bikvil_tracking"], env=dict(bus_env, BIKVIL_INSTANCE=n,
                                                                                    BIKVIL_TRACKING_HANDS_WAIT_S="0"),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for n in names]
    # drain stderr so a chatty replica never blocks on a full pipe
    logs = {n: [] for n in names}
    for n, p in zip(names, procs):
        threading.Thread(target=lambda p=p, n=n: logs[n].extend(p.stderr), daemon=True).start()
    live: set[str] = set()

    def all_up() -> bool:   # liveliness: each replica's subscribers are declared before its token
        assert all(p.poll() is None for p in procs), {n: b"".join(v)[-2000:] for n, v in logs.items()}
        live.update(i for _, i in client.alive("tracking", timeout=1.0))
        return set(names) <= live

    def counts(n: str) -> dict[str, int]:   # the replica's status counts (bikvil/status/tracking/<instance>)
        return client.request(topics.SERVICE_STATUS.key(component="tracking", instance=n), None, timeout=5).counts

    try:
        # importing torch, cv2 and sklearn takes a while on loaded machines
        assert wait_for(all_up, 120, interval=0.5), live
        assert wait_subscribed(client, str(topics.DEMO_FRAMES.key(task=demos[0][0], demo="d0")), 30)
        for task, _ in demos:
            f, _ = two_box_demo(T=4, W=96, H=72, task=task, demo="d0")  # objects big enough for depth masks
            publish(client, f, batch=2)
        assert got.wait(lambda: len(got.tracks) >= 4, 120), f"only {len(got.tracks)} of 4 demos tracked"
        # every replica has decided on every demo (tracked or skipped): no duplicate can come after this
        assert wait_for(lambda: all(counts(n).get("demos", 0) == len(demos) for n in names), 60, interval=0.2), \
            {n: counts(n) for n in names}
        assert {n: counts(n).get("demos.tracked", 0) for n in names} == per, {n: counts(n) for n in names}
        by_demo = {}
        for t in got.tracks:
            by_demo.setdefault(t.task, []).append(t.header.source)
        assert sorted(by_demo) == sorted(t for t, _ in demos)
        assert all(len(v) == 1 for v in by_demo.values()), by_demo
        assert {t: v[0] for t, v in by_demo.items()} == dict(demos)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


def test_rendezvous_owner_is_stable_and_moves_little():
    demos = [share_key("task", f"d{i}") for i in range(200)]
    two = {d: owner(d, ["a", "b"]) for d in demos}
    assert two == {d: owner(d, ["b", "a", "a"]) for d in demos}       # order and duplicates do not matter
    assert 60 < sum(v == "a" for v in two.values()) < 140             # roughly even
    three = {d: owner(d, ["a", "b", "c"]) for d in demos}
    assert all(three[d] in (two[d], "c") for d in demos)              # a new replica only takes demos
    assert share_key("t", "d", "task") == "t"
    with pytest.raises(ValueError, match="no live tracking instance"):
        owner("x", [])


def test_settings_from_environment_and_bad_values():
    s = TrackingSettings.from_env({"BIKVIL_TRACKING_N_POINTS": "120", "BIKVIL_TRACKING_FB_MAX_PX": "2.5",
                                   "BIKVIL_TRACKING_REACQUIRE": "off", "BIKVIL_TRACKING_SHARE_BY": "task"})
    assert (s.don.n_points, s.flow.fb_max_px, s.flow.reacquire, s.share_by) == (120, 2.5, False, "task")
    with pytest.raises(ValueError, match="BIKVIL_TRACKING_N_POINTS='many' is not an integer"):
        TrackingSettings.from_env({"BIKVIL_TRACKING_N_POINTS": "many"})
    with pytest.raises(ValueError, match="SHARE_BY must be demo or task"):
        TrackingSettings.from_env({"BIKVIL_TRACKING_SHARE_BY": "random"})
    assert TrackingSettings.from_env({"BIKVIL_TRACKING_WORKERS": "1"}).workers == 1
    with pytest.raises(ValueError, match="WORKERS must be at least 1"):
        TrackingSettings.from_env({"BIKVIL_TRACKING_WORKERS": "0"})
    for key, bad, rule in (("PROP_HAND_ICP_ITERATIONS", "0", "at least 1"), ("PROP_ICP_ITERATIONS", "-1", "at least 1"),
                           ("PROP_RECAPTURE_BELOW", "1.5", "within 0..1"), ("PROP_RECAPTURE_RADIUS_M", "0", "above 0"),
                           ("PROP_HAND_MAX_POINTS", "2", "at least 3"), ("WORK_WIDTH", "-320", "at least 0")):
        with pytest.raises(ValueError, match=f"BIKVIL_TRACKING_{key} must be {rule}"):
            TrackingSettings.from_env({f"BIKVIL_TRACKING_{key}": bad})


def _hands(f, T=None, where=(0.05, 0.0, 0.6)):
    """HandTracks of a demo: a left hand 21 keypoints near ``where`` (camera frame, m), NaN in frame 1."""
    T = f.T if T is None else T
    a = np.tile(np.asarray(where, np.float32), (T, 21, 1))
    a[1] = np.nan
    return HandTracks(task=f.task, demo=f.demo, time=NDArray.from_numpy(np.arange(T) / f.fps),
                      hands={"left_hand": NDArray.from_numpy(a)})


def test_a_demo_waits_for_its_hands_a_bad_one_is_ignored_and_without_them_it_goes_after_the_wait(make_bus,
                                                                                                  tmp_path):
    svc_bus, client = make_bus("tracking"), make_bus("client")
    svc = TrackingService(svc_bus, TrackingSettings(hands_wait_s=3), root=tmp_path).start()
    got = Collector(client)
    assert wait_subscribed(svc_bus, str(topics.DEMO_OBJECTS.key(task="t", demo="d0")))
    assert wait_subscribed(client, str(topics.DEMO_HANDS.key(task="t", demo="d0")))
    counts = lambda: svc_bus.metrics.status().counts   # noqa: E731
    try:
        f, _ = two_box_demo(T=5, W=96, H=72, demo="with")
        publish(client, f)
        assert wait_for(lambda: ("t", "with") in svc.pairing.waiting, 20)       # frames complete, hands awaited
        client.put(topics.DEMO_HANDS.key(task="t", demo="with"), _hands(f, T=4))   # one frame short: ignored
        assert wait_for(lambda: counts().get("rejected.hands") == 1, 10), counts()
        assert ("t", "with") in svc.pairing.waiting and not got.tracks        # the demo still waits
        client.put(topics.DEMO_HANDS.key(task="t", demo="with"), _hands(f))
        assert got.wait(lambda: got.tracks, 60), "no ObjectTracks"
        assert got.wait(lambda: any(p.job == "with" and p.stage == "done" for p in got.progress), 10)
        assert wait_for(lambda: counts().get("demos.with_hands") == 1, 10), counts()
        done = [p for p in got.progress if p.job == "with" and p.stage == "done"][0]
        assert "hands left_hand" in done.message
        bad = _hands(f)                                          # 20 keypoints: refused on arrival
        bad.hands["left_hand"] = NDArray.from_numpy(np.zeros((f.T, 20, 3), np.float32))
        client.put(topics.DEMO_HANDS.key(task="t", demo="late"), bad)
        assert wait_for(lambda: counts().get("rejected.hands") == 2, 10), counts()
        g, _ = two_box_demo(T=5, W=96, H=72, demo="late")
        publish(client, g)                                       # no (good) hands: tracked after the 3 s wait
        assert got.wait(lambda: any(t.demo == "late" for t in got.tracks), 60), "no ObjectTracks without hands"
        assert wait_for(lambda: counts().get("demos.without_hands") == 1, 10), counts()
        assert got.wait(lambda: any(p.job == "late" and p.stage == "done" and "no hands" in p.message
                                    for p in got.progress), 10)
        assert not got.failed, got.failed                          # no hands is not an error
    finally:
        svc.stop()


def test_a_new_tasks_second_demo_starts_once_the_first_has_fixed_its_points(make_bus, tmp_path):
    """The first demo of a task holds the others only until its frame 0 gave the canonical points: the second
    demo's masks are propagated while the first is still being tracked, on the first one's references."""
    svc = TrackingService(make_bus("tracking"), TrackingSettings(hands_wait_s=0), root=tmp_path)
    events, lock = [], threading.Lock()

    def note(task, demo, stage, done, total, message=""):
        with lock:
            events.append((demo, stage, done))
    svc.progress = note
    d0, _ = two_box_demo(T=12, W=96, H=72, demo="d0", with_masks=False)
    d1, _ = two_box_demo(T=12, W=96, H=72, demo="d1", with_masks=False)
    first = threading.Thread(target=svc.run, args=(d0,))
    first.start()
    assert wait_for(lambda: ("d0", "masks", 0) in events, 30)
    second = threading.Thread(target=svc.run, args=(d1,))
    second.start()
    first.join(120)
    second.join(120)
    assert ("d0", "done", 1) in events and ("d1", "done", 1) in events
    d1_moving = events.index(next(e for e in events if e[:2] == ("d1", "masks") and e[2] >= 1))
    d0_lifting = events.index(next(e for e in events if e[:2] == ("d0", "lift")))
    assert d1_moving < d0_lifting, "the second demo waited for the whole first one"
    assert sorted(svc.store.load("t", d0.objects)) == sorted(d0.objects)
