"""The tracking adapter: FrameBatches from the bus → the core → ObjectTracks and Progress on the bus.

Subscribes ``bikvil/demo/*/*/frames``; assembles each demo (batches carry first/total); when a demo is complete
and this replica owns it (:mod:`.sharing`), tracks it on a worker thread and publishes
``topics.DEMO_OBJECTS`` and ``topics.PROGRESS`` (``bikvil/progress/tracking/<task>/<demo>``). Bad frames or demos that
cannot be tracked end with a Progress of stage ``failed`` whose message says why; the service keeps serving.
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

from bikvil_proto.common import Progress
from bikvil_proto.perception import FrameBatch
from bikvil_shared import topics
from bikvil_shared.bus import Bus
from bikvil_shared.config import data_dir

from .don.model import DonModelError, ModelCache
from .frames import DemoAssembler, DemoFrames, FrameError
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
        self._asm: dict[tuple[str, str], tuple[DemoAssembler, float]] = {}
        self._jobs: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.processed: list[str] = []
        self.skipped: list[str] = []
        self._members: set[str] = set()  # tracking replicas seen alive by the liveliness subscriber
        self._worker = threading.Thread(target=self._work, name="tracking-worker", daemon=True)

    # -- bus side ---------------------------------------------------------------------------------
    def start(self) -> "TrackingService":
        self.bus.watch_alive(self._on_alive)
        self._worker.start()
        self.bus.subscribe(topics.DEMO_FRAMES, self.on_batch)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._jobs.put(None)
        self._worker.join(10)

    def progress(self, task: str, demo: str, stage: str, done: float, total: float, message: str = "") -> None:
        try:
            self.bus.put(topics.PROGRESS.key(service="tracking", task=task, job=demo),
                         Progress(job=demo, stage=stage, done=float(done), total=float(total), message=message))
        except Exception:
            log.exception("could not publish progress of %s/%s", task, demo)

    def on_batch(self, key: str, b: FrameBatch) -> None:
        try:
            topics.check_name("task", b.task)
            topics.check_name("demo", b.demo)
        except ValueError as e:
            log.warning("frames on %s refused: %s", key, e)
            return
        k = (b.task, b.demo)
        now = time.time()
        with self._lock:
            for old, (_, seen) in list(self._asm.items()):
                if now - seen > self.s.assembly_timeout_s:
                    del self._asm[old]
                    log.warning("demo %s/%s: frames stopped arriving; dropped", *old)
            try:
                asm = self._asm[k][0] if k in self._asm else DemoAssembler(b, self.s.max_frames)
                done = asm.add(b)
            except FrameError as e:
                self._asm.pop(k, None)
                log.warning("%s", e)
                self.progress(b.task, b.demo, "failed", 0, 1, str(e))
                return
            if not done:
                self._asm[k] = (asm, now)
                return
            self._asm.pop(k, None)
        self._jobs.put(asm)

    # -- worker side ------------------------------------------------------------------------------
    def _work(self) -> None:
        while not self._stop.is_set():
            asm = self._jobs.get()
            if asm is None:
                return
            h = asm.head
            try:
                frames = asm.frames()
                if not self.owns(h.task, h.demo):
                    self.skipped.append(f"{h.task}/{h.demo}")
                    continue
                self.run(frames)
            except (FrameError, DonModelError, ValueError) as e:
                log.warning("demo %s/%s failed: %s", h.task, h.demo, e)
                self.progress(h.task, h.demo, "failed", 0, 1, str(e))
            except Exception as e:
                log.exception("demo %s/%s failed", h.task, h.demo)
                self.progress(h.task, h.demo, "failed", 0, 1, f"internal error: {type(e).__name__}: {e}")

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
        self.progress(f.task, f.demo, "done", 1, 1, f"{len(f.objects)} objects, {f.T} frames")
        log.info("demo %s/%s tracked: %d objects, %d frames", f.task, f.demo, len(f.objects), f.T)


def start(bus: Bus) -> callable:
    svc = TrackingService(bus).start()
    return svc.stop
