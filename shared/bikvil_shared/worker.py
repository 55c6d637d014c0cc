"""Worker threads with a job queue: what every service adapter runs its slow work on.

Bus callbacks only check and ``put`` a job; the worker calls ``handle(job)`` for each, in order. A job whose
handler raises does not stop the worker: ``on_error(job, exc)`` is called (a service publishes the failure as a
status there) and the next job runs. ``stop()`` finishes the job in hand and ends the thread; jobs still queued
are dropped (they are re-sent: nothing on the bus is lost by a restart).

    w = Worker("tracking", self.run_demo, on_error=self.fail_demo).start()
    w.put(frames)          # from a bus callback
    w.stop()

``key``: jobs with the same key as one queued or in hand are not queued again (``put`` returns False): a demo's
frames re-sent after a deadline while the demo waits or is processed are not processed twice.

``threads``: that many threads take jobs from the one queue (jobs then run side by side, not in order; numpy,
OpenCV and SciPy release the interpreter in their loops, so two threads use two cores for much of the time).

``batch=True``: ``handle`` gets a list: the job and every job that arrives within ``batch_wait`` seconds after it
(the learner learns a burst of demos once).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any, Callable, Hashable

log = logging.getLogger("bikvil.worker")

_STOP = object()


class Worker:
    def __init__(self, name: str, handle: Callable[[Any], None],
                 on_error: Callable[[Any, BaseException], None] | None = None, batch: bool = False,
                 batch_wait: float = 0.0, key: Callable[[Any], Hashable] | None = None, threads: int = 1):
        if threads < 1 or (batch and threads != 1):
            raise ValueError(f"worker {name}: threads must be >= 1 (and 1 with batch), got {threads}")
        self.name = name
        self.key = key
        self._keys: set = set()            # keys of the jobs queued or in hand
        self._keys_lock = threading.Lock()
        self.handle = handle
        self.on_error = on_error
        self.batch, self.batch_wait = batch, float(batch_wait)
        self._q: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._run, name=f"{name}-worker-{k}", daemon=True)
                         for k in range(threads)]
        self._done_lock = threading.Lock()
        self.done = 0      #: jobs (or bursts) handled, failed ones included

    def start(self) -> "Worker":
        for t in self._threads:
            t.start()
        return self

    def put(self, job: Any) -> bool:
        """Queue ``job`` (never blocks); False, and nothing queued, when a job of the same ``key`` is queued or in
        hand."""
        if self.key is not None:
            k = self.key(job)
            with self._keys_lock:
                if k in self._keys:
                    return False
                self._keys.add(k)
        self._q.put(job)
        return True

    def pending(self) -> int:
        """Jobs queued or in hand, not finished yet."""
        return self._q.unfinished_tasks

    def stop(self, timeout: float = 30.0) -> None:
        """Finish the jobs in hand, end the threads (waits up to ``timeout`` s)."""
        self._stop.set()
        for _ in self._threads:
            self._q.put(_STOP)
        end = time.monotonic() + timeout
        for t in self._threads:
            if t.is_alive() and threading.current_thread() is not t:
                t.join(max(0.0, end - time.monotonic()))

    @property
    def alive(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def _next_batch(self, first: Any) -> list:
        batch, end = [first], time.monotonic() + self.batch_wait
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return batch
            try:
                job = self._q.get(timeout=left)
            except queue.Empty:
                return batch
            if job is _STOP:
                self._q.task_done()
                self._stop.set()
                return batch
            batch.append(job)

    def _run(self) -> None:
        while not self._stop.is_set():
            job = self._q.get()
            if job is _STOP:
                self._q.task_done()
                return
            work = self._next_batch(job) if self.batch else job
            n = len(work) if self.batch else 1
            try:
                self.handle(work)
            except Exception as e:  # one bad job never stops the worker
                if self.on_error is None:
                    log.exception("%s: job failed", self.name)
                else:
                    try:
                        self.on_error(work, e)
                    except Exception:
                        log.exception("%s: error handler failed", self.name)
            finally:
                with self._done_lock:
                    self.done += 1
                if self.key is not None:
                    with self._keys_lock:
                        for j in (work if self.batch else [work]):
                            self._keys.discard(self.key(j))
                for _ in range(n):
                    self._q.task_done()
