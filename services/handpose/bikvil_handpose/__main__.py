"""``python -m bikvil_handpose`` (in the handpose environment): FrameBatch in, HandTracks out.

Subscribes ``topics.DEMO_FRAMES``, collects each demo's frames, runs :func:`estimate_demo` in a worker
thread once all frames are in and publishes HandTracks on ``topics.DEMO_HANDS`` with Progress on
``topics.PROGRESS`` (``bikvil/progress/handpose/<task>/<demo>``) (stage ``failed`` with the reason when a demo cannot be processed).
Demos whose hand keypoints came with the bundle (``hands_given``) are left to ingest.
"""
from __future__ import annotations

import logging
import queue
import sys
import threading

import numpy as np

from bikvil_proto import NDArray, Progress
from bikvil_proto.perception import FrameBatch, HandTracks
from bikvil_shared import topics
from bikvil_shared.bus import Bus
from bikvil_shared.service import run

from .core import estimate_demo
from .detect import HandposeError
from .frames import DemoBuffer, intrinsics
from .settings import HandposeSettings

log = logging.getLogger("bikvil.handpose")


class HandposeService:
    def __init__(self, bus: Bus, settings: HandposeSettings):
        self.bus, self.settings = bus, settings
        self.buffers: dict[tuple[str, str], DemoBuffer] = {}
        self.jobs: queue.Queue = queue.Queue()
        self.lock = threading.Lock()
        self.worker = threading.Thread(target=self._work, name="handpose-worker", daemon=True)

    def start(self) -> None:
        self.worker.start()
        self.bus.subscribe(topics.DEMO_FRAMES, self.on_frames)

    def stop(self) -> None:
        self.jobs.put(None)
        self.worker.join(timeout=30)

    def _progress(self, task: str, demo: str, stage: str, done: float, total: float, message: str = "") -> None:
        self.bus.put(topics.PROGRESS.key(service="handpose", task=task, job=demo),
                     Progress(job=demo, stage=stage, done=done, total=total, message=message), block=False)

    def on_frames(self, key: str, fb: FrameBatch) -> None:
        if fb.hands_given:
            return
        k = (fb.task, fb.demo)
        try:
            with self.lock:
                buf = self.buffers.get(k)
                if buf is None:
                    buf = DemoBuffer.start(fb)
                    while len(self.buffers) >= self.settings.max_pending_demos:  # drop the oldest unfinished
                        old = next(iter(self.buffers))
                        log.warning("dropping unfinished demo %s/%s (too many pending)", *old)
                        del self.buffers[old]
                    self.buffers[k] = buf
                else:
                    buf.add(fb)
                done = buf.complete
                n = len(buf.rgb)
                if done:
                    del self.buffers[k]
        except HandposeError as e:
            log.warning("%s", e)
            self._progress(fb.task, fb.demo, "failed", 0, fb.total, str(e))
            return
        self._progress(fb.task, fb.demo, "receiving", n, buf.total)
        if done:
            self.jobs.put(buf)

    def _work(self) -> None:
        while True:
            buf = self.jobs.get()
            if buf is None:
                return
            try:
                self.process(buf)
            except HandposeError as e:
                log.warning("%s", e)
                self._progress(buf.task, buf.demo, "failed", 0, buf.total, str(e))
            except Exception as e:  # never let one demo stop the service
                log.exception("demo %s/%s failed", buf.task, buf.demo)
                self._progress(buf.task, buf.demo, "failed", 0, buf.total, f"{type(e).__name__}: {e}")

    def process(self, buf: DemoBuffer) -> HandTracks:
        where = f"demo {buf.task}/{buf.demo}"
        self._progress(buf.task, buf.demo, "detecting", 0, buf.total)
        rgb, depth, masks = buf.decode()
        every = max(1, buf.total // 10)

        def report(done: int, total: int) -> None:
            if done % every == 0 or done == total:
                self._progress(buf.task, buf.demo, "detecting", done, total)

        res = estimate_demo(rgb, depth, intrinsics(buf.camera, where), self.settings, masks=masks,
                            hands=buf.hands, where=where, progress=report)
        t = np.arange(buf.total, dtype=np.float64) / buf.fps
        msg = HandTracks(task=buf.task, demo=buf.demo, time=NDArray.from_numpy(t),
                         hands={k: NDArray.from_numpy(v) for k, v in res.hands.items()},
                         score={k: NDArray.from_numpy(v) for k, v in res.score.items()})
        self.bus.put(topics.DEMO_HANDS.key(task=buf.task, demo=buf.demo), msg)
        seen = {k: int(np.isfinite(v).all(axis=(1, 2)).sum()) for k, v in res.hands.items()}
        self._progress(buf.task, buf.demo, "done", buf.total, buf.total, f"hands seen in frames: {seen}")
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
