"""``python -m bikvil_handpose`` (in the handpose environment): FrameBatch in, HandTracks out.

Subscribes ``topics.DEMO_FRAMES``, collects each demo's frames (the shared assembler), runs :func:`estimate_demo`
on the shared worker once all frames are in and publishes HandTracks on ``topics.DEMO_HANDS`` with Progress on
``topics.PROGRESS`` (``bikvil/progress/handpose/<task>/<demo>``); a demo that cannot be processed ends with a
DemoStatus ``failed`` with the reason.
Demos whose hand keypoints came with the bundle (``hands_given``) are left to ingest.
"""
from __future__ import annotations

import logging
import sys
import time

import numpy as np

from bikvil_proto import NDArray, Progress
from bikvil_proto.demo import DemoStatus
from bikvil_proto.perception import FrameBatch, HandTracks
from bikvil_shared import topics
from bikvil_shared.bus import Bus
from bikvil_shared.frames import DemoFrameBuffer, FrameAssembler, FrameError
from bikvil_shared.metrics import observe_stages
from bikvil_shared.service import run
from bikvil_shared.worker import Worker

from .core import estimate_demo
from .detect import HandposeError
from .settings import HandposeSettings

log = logging.getLogger("bikvil.handpose")


class HandposeService:
    """Frames in (assembled by :class:`~bikvil_shared.frames.FrameAssembler`), one demo at a time on a
    :class:`~bikvil_shared.worker.Worker`, HandTracks out; a demo that cannot be processed fails by DemoStatus."""

    def __init__(self, bus: Bus, settings: HandposeSettings):
        self.bus, self.settings = bus, settings
        self.frames = FrameAssembler(max_pending=settings.max_pending_demos)
        self.worker = Worker("handpose", self.process, on_error=self._on_error,
                             key=lambda buf: (buf.head.task, buf.head.demo))   # a re-send is not queued twice

    def start(self) -> None:
        self.worker.start()
        self.bus.subscribe(topics.DEMO_FRAMES, self.on_frames)

    def stop(self) -> None:
        self.worker.stop()

    def _progress(self, task: str, demo: str, stage: str, done: float, total: float, message: str = "") -> None:
        self.bus.put(topics.PROGRESS.key(service="handpose", task=task, job=demo),
                     Progress(job=demo, stage=stage, done=done, total=total, message=message), block=False)

    def _fail(self, task: str, demo: str, message: str) -> None:
        """Give up on a demo: a DemoStatus ``failed`` with the reason (the one way failures travel)."""
        if getattr(self.bus, "metrics", None) is not None:
            self.bus.metrics.count("failures")
        self.bus.put(topics.DEMO_STATUS.key(task=task, demo=demo),
                     DemoStatus.failure(task, demo, "handpose", message, self.bus.instance))

    def on_frames(self, key: str, fb: FrameBatch) -> None:
        if fb.hands_given:
            return
        try:
            buf = self.frames.add(fb)
        except FrameError as e:
            log.warning("%s", e)
            self._fail(fb.task, fb.demo, str(e))
            return
        self._progress(fb.task, fb.demo, "receiving", len(buf.rgb), buf.head.total)
        if buf.complete and not self.worker.put(buf):   # ingest re-sent the frames while we work on them
            log.info("demo %s/%s: frames again while it is queued or processed; not queued twice", fb.task, fb.demo)

    def _on_error(self, buf: DemoFrameBuffer, e: BaseException) -> None:
        h = buf.head
        if isinstance(e, (HandposeError, FrameError)):
            log.warning("%s", e)
            self._fail(h.task, h.demo, str(e))
        else:  # never let one demo stop the service
            log.error("demo %s/%s failed", h.task, h.demo, exc_info=e)
            self._fail(h.task, h.demo, f"{type(e).__name__}: {e}")

    def process(self, buf: DemoFrameBuffer) -> HandTracks:
        h = buf.head
        where = f"demo {h.task}/{h.demo}"
        self._progress(h.task, h.demo, "detecting", 0, h.total)
        t0 = time.perf_counter()
        f = buf.decode()
        decode_s = time.perf_counter() - t0
        every = max(1, f.T // 10)

        def report(done: int, total: int) -> None:
            if done % every == 0 or done == total:
                self._progress(f.task, f.demo, "detecting", done, total)

        res = estimate_demo(f.rgb, f.depth, f.camera, self.settings, masks=f.masks, hands=f.hands, where=where,
                            progress=report)
        t = np.arange(f.T, dtype=np.float64) / f.fps
        msg = HandTracks(task=f.task, demo=f.demo, time=NDArray.from_numpy(t),
                         hands={k: NDArray.from_numpy(v) for k, v in res.hands.items()},
                         score={k: NDArray.from_numpy(v) for k, v in res.score.items()})
        self.bus.put(topics.DEMO_HANDS.key(task=f.task, demo=f.demo), msg)
        observe_stages(self.bus, {"decode": decode_s, **res.timings})     # the stage breakdown in /metrics
        seen = {k: int(np.isfinite(v).all(axis=(1, 2)).sum()) for k, v in res.hands.items()}
        self._progress(f.task, f.demo, "done", f.T, f.T, f"hands seen in frames: {seen}")
        log.info("%s: hands %s", where, seen)
        return msg


def start(bus: Bus):
    svc = HandposeService(bus, HandposeSettings.from_env())
    svc.start()
    return svc.stop


def main() -> int:
    try:
        HandposeSettings.from_env()
    except ValueError as e:
        print(f"bikvil handpose: {e}", file=sys.stderr)
        return 2
    return run("handpose", start)


if __name__ == "__main__":
    sys.exit(main())
