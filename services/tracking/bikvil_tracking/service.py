"""The tracking adapter: FrameBatches from the bus → the core → ObjectTracks and Progress on the bus.

Subscribes ``bikvil/demo/*/*/frames``; assembles each demo (batches carry first/total); a complete demo waits
up to ``hands_wait_s`` for its HandTracks (``topics.DEMO_HANDS``, handpose's hand keypoints: the held-object
prior, :mod:`.held`; :mod:`.pairing`), then, when this replica owns it (:mod:`.sharing`), is tracked on a worker
thread (without hands after the wait: said in the log and the ``done`` Progress, counted ``demos.without_hands``;
a HandTracks that does not fit its demo is ignored, counted ``rejected.hands``) and publishes
``topics.DEMO_OBJECTS`` and ``topics.PROGRESS`` (``bikvil/progress/tracking/<task>/<demo>``). Bad frames or demos that
cannot be tracked end with a DemoStatus ``failed`` whose message says why; the service keeps serving.
"""
from __future__ import annotations

import logging
import threading
import time

import numpy as np
from pathlib import Path

from bikvil_proto.common import Progress
from bikvil_proto.demo import DemoStatus
from bikvil_proto.perception import FrameBatch, HandTracks
from bikvil_shared import topics
from bikvil_shared.bus import Bus
from bikvil_shared.config import data_dir
from bikvil_shared.frames import DemoFrameBuffer, FrameAssembler, FrameError
from bikvil_shared.metrics import observe_stages
from bikvil_shared.worker import Worker

from .don.model import DonModelError, ModelCache
from .frames import DemoFrames, demo_frames
from .pairing import HandsError, HandsPairing, hands_of
from .pipeline import track_demo
from .settings import TrackingSettings
from .sharing import owner, share_key
from .store import CanonicalStore

log = logging.getLogger("bikvil.tracking")


class TrackingService:
    def __init__(self, bus: Bus, settings: TrackingSettings | None = None, root: Path | None = None):
        self.bus = bus
        self.s = settings or TrackingSettings.from_env()
        root = Path(root) if root else data_dir()
        self.models = ModelCache(self.s.don.checkpoint_dir or root / "don")
        self.store = CanonicalStore(root / "tracking" / "canonical")
        self.frames = FrameAssembler(self.s.max_frames, max_pending=1000, timeout_s=self.s.assembly_timeout_s)
        # a job is (frames, hands or None); a re-send is not queued twice
        self.worker = Worker("tracking", self._track, on_error=self._on_error,
                             key=lambda job: (job[0].head.task, job[0].head.demo), threads=self.s.workers)
        self._first_demo: dict[str, threading.Lock] = {}   # per task: held while a demo fixes its canonical points
        self._lock = threading.Lock()
        self.pairing = HandsPairing(self.s.hands_wait_s, count=lambda buf: buf.head.total)
        self._stopping = threading.Event()
        self._timer = threading.Thread(target=self._deadlines, name="tracking-hands-wait", daemon=True)
        self.processed: list[str] = []
        self.skipped: list[str] = []
        self._members: set[str] = set()  # tracking replicas seen alive by the liveliness subscriber

    # -- bus side ---------------------------------------------------------------------------------
    def start(self) -> "TrackingService":
        self.bus.watch_alive(self._on_alive)
        self.worker.start()
        self._timer.start()
        self.bus.subscribe(topics.DEMO_HANDS, self.on_hands)
        self.bus.subscribe(topics.DEMO_FRAMES, self.on_batch)
        self.bus.queryable(topics.SCENE_PERCEIVE.all(), self.on_scene)
        return self

    def on_scene(self, key: str, req) -> object:
        """Scene perception (:mod:`.scene`) of a SceneRequest with the task's canonical references; a SceneError
        (a ValueError) is answered as an ErrorReply that names what is missing."""
        from .scene import SceneSettings, answer

        if req is None:
            raise ValueError("a scene query needs a SceneRequest payload")
        task = topics.SCENE_PERCEIVE.parse(key)["task"]
        if req.task != task:
            raise ValueError(f"the request is for task {req.task!r} but was sent on {key}")
        objs = sorted(p.stem for p in (self.store.root / task).glob("*.npz")) if (self.store.root / task).is_dir() \
            else []
        return answer(req, self.store.load(task, objs), self.s, SceneSettings.from_env())

    def stop(self) -> None:
        self._stopping.set()
        self.worker.stop(10)

    def progress(self, task: str, demo: str, stage: str, done: float, total: float, message: str = "") -> None:
        try:
            self.bus.put(topics.PROGRESS.key(service="tracking", task=task, job=demo),
                         Progress(job=demo, stage=stage, done=float(done), total=float(total), message=message))
        except Exception:
            log.exception("could not publish progress of %s/%s", task, demo)

    def count(self, what: str, stage: str = "") -> None:
        """One more ``what`` (``what.stage``) in the instance's status counts (``bikvil/status/tracking/<instance>``)."""
        if getattr(self.bus, "metrics", None) is not None:
            self.bus.metrics.count(what, stage=stage)

    def fail(self, task: str, demo: str, message: str) -> None:
        """Give up on a demo: a DemoStatus ``failed`` with the reason (the one way failures travel)."""
        self.count("failures")
        try:
            self.bus.put(topics.DEMO_STATUS.key(task=task, demo=demo),
                         DemoStatus.failure(task, demo, "tracking", message, self.bus.instance))
        except Exception:
            log.exception("could not publish the failure of %s/%s", task, demo)

    def on_batch(self, key: str, b: FrameBatch) -> None:
        """Collect a demo's batches (the shared assembler); a complete demo goes to the worker."""
        try:
            buf = self.frames.add(b)
        except FrameError as e:
            log.warning("%s", e)
            self.fail(b.task, b.demo, str(e))
            return
        for old in self.frames.dropped[:]:
            self.frames.dropped.remove(old)
            log.warning("demo %s/%s: frames stopped arriving; dropped", *old)
        if buf.complete:
            with self._lock:
                job = self.pairing.frames((b.task, b.demo), buf, time.monotonic())
            self._rejections()
            if job is None:
                log.info("demo %s/%s: frames complete; waiting up to %.0f s for its hands", b.task, b.demo,
                         self.s.hands_wait_s)
            self._queue(job)

    def on_hands(self, key: str, msg: HandTracks) -> None:
        """A demo's HandTracks: checked ((T, 21, 3) per hand, T its time stamps and its frames', finite or NaN),
        then the demo waiting for them goes to the worker; a bad one is ignored, counted ``rejected.hands``."""
        k = (msg.task, msg.demo)
        try:
            hands = hands_of(msg)
        except HandsError as e:
            log.warning("%s; ignored (the demo is tracked without hands after the wait)", e)
            self.count("rejected", stage="hands")
            return
        with self._lock:
            job = self.pairing.hands(k, hands, time.monotonic())
        self._rejections()
        if job is not None:
            log.info("demo %s/%s: hands in (%s)", msg.task, msg.demo, ", ".join(sorted(hands)) or "none")
        self._queue(job)

    def _rejections(self) -> None:
        with self._lock:
            why, self.pairing.rejected[:] = list(self.pairing.rejected), []
        for w in why:
            log.warning("%s; ignored", w)
            self.count("rejected", stage="hands")

    def _deadlines(self) -> None:
        """Demos whose hands did not come within ``hands_wait_s`` go to the worker without them."""
        while not self._stopping.wait(0.5):
            with self._lock:
                jobs = self.pairing.due(time.monotonic())
            for job in jobs:
                h = job[0].head
                log.info("demo %s/%s: no hands within %.0f s (handpose down or behind); tracking without them",
                         h.task, h.demo, self.s.hands_wait_s)
                self._queue(job)

    def _queue(self, job: tuple | None) -> None:
        if job is not None and not self.worker.put(job):   # ingest re-sent the frames while we work on them
            h = job[0].head
            log.info("demo %s/%s: frames again while it is queued or tracked; not queued twice", h.task, h.demo)

    # -- worker side ------------------------------------------------------------------------------
    def _track(self, job: tuple[DemoFrameBuffer, dict | None]) -> None:
        buf, hands = job
        h = buf.head
        if not self.owns(h.task, h.demo):
            self.skipped.append(f"{h.task}/{h.demo}")
            self.count("demos", "skipped")       # counts: demos (decided), demos.skipped, demos.tracked
            return
        t0 = time.perf_counter()
        f = demo_frames(buf)
        observe_stages(self.bus, {"decode": time.perf_counter() - t0})
        self.run(f, hands)     # hands: checked against the frame count by the pairing

    def _on_error(self, job: tuple[DemoFrameBuffer, dict | None], e: BaseException) -> None:
        h = job[0].head
        if isinstance(e, (FrameError, DonModelError, ValueError)):
            log.warning("demo %s/%s failed: %s", h.task, h.demo, e)
            self.fail(h.task, h.demo, str(e))
        else:
            log.error("demo %s/%s failed", h.task, h.demo, exc_info=e)
            self.fail(h.task, h.demo, f"internal error: {type(e).__name__}: {e}")

    def _on_alive(self, service: str, instance: str, alive: bool) -> None:
        if service != "tracking":
            return
        with self._lock:
            (self._members.add if alive else self._members.discard)(instance)

    def owns(self, task: str, demo: str) -> bool:
        """Membership is the union of the liveliness subscriber's view and a fresh liveliness query: under load
        either alone can miss a replica for a moment, and a missed replica makes two owners of one demo."""
        with self._lock:
            live = set(self._members)
        live |= {i for _, i in self.bus.alive("tracking")} | {self.bus.instance}
        me = owner(share_key(task, demo, self.s.share_by), live) == self.bus.instance
        log.info("demo %s/%s: %s (live replicas: %s)", task, demo, "mine" if me else "not mine", sorted(live))
        return me

    def run(self, f: DemoFrames, hands: dict[str, np.ndarray] | None = None) -> None:
        """Track one complete demo and publish its ObjectTracks; ``hands``: its HandTracks' keypoints (name →
        (T, 21, 3) camera frame, m; :func:`.pairing.hands_of`), None when they did not come."""
        models = {}
        for o in f.objects:
            cat = f.categories.get(o, o)
            m = self.models.get(cat)
            if m is not None:
                models[cat] = m
        every = max(1, self.s.progress_every)

        def prog(stage: str, done: float, total: float) -> None:
            if stage != "flow" or int(done) % every == 0 or done == total:
                self.progress(f.task, f.demo, stage, done, total)

        def track(on_refs=None):
            return track_demo(f, self.s, models, self.store.load(f.task, f.objects), prog, source=self.bus.instance,
                              hands=hands, on_refs=on_refs)

        if set(self.store.load(f.task, f.objects)) >= set(f.objects):
            res = track()
        else:
            # this demo fixes canonical points: the task's demos on the other threads wait for them (for its
            # frame 0, where they are fixed, not for all of it) instead of racing to fix their own
            with self._lock:
                first = self._first_demo.setdefault(f.task, threading.Lock())
            lost: list[str] = []
            held = True

            def commit(new_refs: dict) -> None:
                nonlocal held
                try:
                    lost.extend(self.store.commit(f.task, new_refs) if new_refs else [])
                finally:
                    held = False
                    first.release()

            first.acquire()
            try:
                res = track(commit)
            finally:
                if held:                          # failed before its frame 0 was done
                    first.release()
            if lost:
                log.info("demo %s/%s: another replica fixed the canonical points first; re-matching", f.task,
                         f.demo)
                res = track()
        self.bus.put(topics.DEMO_OBJECTS.key(task=f.task, demo=f.demo), res.tracks)
        observe_stages(self.bus, res.timings)     # the stage breakdown in ingest's /metrics
        self.processed.append(f"{f.task}/{f.demo}")
        self.count("demos", "tracked")
        self.count("demos.with_hands" if hands is not None else "demos.without_hands")
        with_ = f"hands {', '.join(sorted(hands)) or 'none found'}" if hands is not None else "no hands (not in time)"
        self.progress(f.task, f.demo, "done", 1, 1, f"{len(f.objects)} objects, {f.T} frames, {with_}")
        log.info("demo %s/%s tracked: %d objects, %d frames, %s", f.task, f.demo, len(f.objects), f.T, with_)


def start(bus: Bus) -> callable:
    svc = TrackingService(bus).start()
    return svc.stop
