"""The tracking adapter: FrameBatches from the bus → the core → ObjectTracks and Progress on the bus.

Subscribes ``bikvil/demo/*/*/frames``; assembles each demo (batches carry first/total); when a demo is complete
and this replica owns it (:mod:`.sharing`), tracks it on a worker thread and publishes
``topics.DEMO_OBJECTS`` and ``topics.PROGRESS`` (``bikvil/progress/tracking/<task>/<demo>``). Bad frames or demos that
cannot be tracked end with a DemoStatus ``failed`` whose message says why; the service keeps serving.
"""
from __future__ import annotations

import logging
import threading
from pathlib import Path

from bikvil_proto.common import Progress
from bikvil_proto.demo import DemoStatus
from bikvil_proto.perception import FrameBatch
from bikvil_shared import topics
from bikvil_shared.bus import Bus
from bikvil_shared.config import data_dir
from bikvil_shared.frames import DemoFrameBuffer, FrameAssembler, FrameError
from bikvil_shared.worker import Worker

from .don.model import DonModelError, ModelCache
from .frames import DemoFrames, demo_frames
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
        self.worker = Worker("tracking", self._track, on_error=self._on_error,
                             key=lambda buf: (buf.head.task, buf.head.demo))   # a re-send is not queued twice
        self._lock = threading.Lock()
        self.processed: list[str] = []
        self.skipped: list[str] = []
        self._members: set[str] = set()  # tracking replicas seen alive by the liveliness subscriber

    # -- bus side ---------------------------------------------------------------------------------
    def start(self) -> "TrackingService":
        self.bus.watch_alive(self._on_alive)
        self.worker.start()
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
        if buf.complete and not self.worker.put(buf):   # ingest re-sent the frames while we work on them
            log.info("demo %s/%s: frames again while it is queued or tracked; not queued twice", b.task, b.demo)

    # -- worker side ------------------------------------------------------------------------------
    def _track(self, buf: DemoFrameBuffer) -> None:
        h = buf.head
        if not self.owns(h.task, h.demo):
            self.skipped.append(f"{h.task}/{h.demo}")
            self.count("demos", "skipped")       # counts: demos (decided), demos.skipped, demos.tracked
            return
        self.run(demo_frames(buf))

    def _on_error(self, buf: DemoFrameBuffer, e: BaseException) -> None:
        h = buf.head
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

    def run(self, f: DemoFrames) -> None:
        """Track one complete demo and publish its ObjectTracks."""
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

        refs = self.store.load(f.task, f.objects)
        res = track_demo(f, self.s, models, refs, prog, source=self.bus.instance)
        if res.new_refs and self.store.commit(f.task, res.new_refs):
            log.info("demo %s/%s: another replica fixed the canonical points first; re-matching", f.task, f.demo)
            res = track_demo(f, self.s, models, self.store.load(f.task, f.objects), prog, source=self.bus.instance)
        self.bus.put(topics.DEMO_OBJECTS.key(task=f.task, demo=f.demo), res.tracks)
        self.processed.append(f"{f.task}/{f.demo}")
        self.count("demos", "tracked")
        self.progress(f.task, f.demo, "done", 1, 1, f"{len(f.objects)} objects, {f.T} frames")
        log.info("demo %s/%s tracked: %d objects, %d frames", f.task, f.demo, len(f.objects), f.T)


def start(bus: Bus) -> callable:
    svc = TrackingService(bus).start()
    return svc.stop
