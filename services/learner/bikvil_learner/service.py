"""The learner service: demos in, task models out.

Core (:class:`LearnerCore`, no bus): keeps every demo of every task in the durable :class:`DemoStore`, re-learns a
task, numbers its models (revisions go on counting across restarts) and diffs each model against the previous one.
It keeps a :class:`~bikvil_learner.cache.LearnCache` per task, so a re-learn after one new demo computes only that
demo's own part and the cross-demo steps (the model is the same as from scratch).

Adapter (:class:`LearnerService`, thin): subscribes to ``topics.DEMO_TRAJECTORY`` (DemoTrajectory); the
subscriber only validates and queues, a worker thread stores and learns — demos that arrive during a learn wait in
the queue, never lost; a burst is learned once. It publishes ``TaskModelUpdate`` on ``bikvil/task/<task>/model``
(congestion control BLOCK), answers queries on that key with the latest update, reports progress on
``bikvil/progress/learner/<task>/model`` and each demo's fate as a DemoStatus (``learned`` or ``failed`` with the reason)
on ``bikvil/demo/<task>/<demo>/status``. On start-up it reloads the stored demos and re-learns every task: a new
revision only when the model changed, else it re-announces the stored latest update as it is (same revision). A
learner error is reported and the service carries on: a new demo the learner cannot use with the task's other demos
is moved to the store's ``rejected/`` folder (kept on disk, with the reason) so it does not block the task's later
demos.
"""
from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Callable

import msgspec

from bikvil_proto import Progress, encode
from bikvil_proto.common import Ack, ErrorReply, Header
from bikvil_proto.demo import DemoInventory, DemoStatus, DemoTrajectory
from bikvil_proto.model import ModelGraph, TaskModel, TaskModelUpdate
from bikvil_shared import topics
from bikvil_shared.config import data_dir
from bikvil_shared.worker import Worker
from bikvil_shared.trajectory import Demo, TrajectoryError

from .cache import LearnCache
from .diff import describe, model_diff
from .learn import learn
from .settings import ServiceSettings, Settings
from .store import Added, DemoStore

log = logging.getLogger("bikvil.learner")


def same_model(a: TaskModel, b: TaskModel) -> bool:
    """True when two models are equal in everything but their headers (who learned them, when)."""
    blank = Header(stamp=0.0)
    return encode(msgspec.structs.replace(a, header=blank)) == encode(msgspec.structs.replace(b, header=blank))


class LearnerCore:
    """Store, learn, number and diff — everything of the service but the bus."""

    def __init__(self, store: DemoStore, learn_fn: Callable | None = None, source: str = "learner",
                 settings: Settings | None = None):
        """``learn_fn(demos, progress=)`` replaces the learner (no cache then); else :func:`bikvil_learner.learn`
        with ``settings`` (default ``Settings()``) and a per-task cache."""
        self.store = store
        self.learn_fn = learn_fn
        self.settings = settings
        self.source = source
        self.caches: dict[str, LearnCache] = {}   #: task -> the demo-local results of its last learn
        self._latest: dict[str, TaskModelUpdate] = {}
        self._lock = threading.Lock()

    def start(self) -> list[str]:
        """Load the stored demos and last updates; returns the tasks that have demos (to re-learn)."""
        tasks = self.store.load()
        for t in tasks:
            up = self.store.load_update(t)
            if up is not None:
                with self._lock:
                    self._latest[t] = up
        return tasks

    def add(self, demo: Demo) -> Added:
        """Keep ``demo`` durably; TrajectoryError if invalid."""
        return self.store.add(demo)

    def latest(self, task: str) -> TaskModelUpdate | None:
        with self._lock:
            return self._latest.get(task)

    def relearn(self, task: str, progress: Callable | None = None, exclude=()) -> TaskModelUpdate:
        """Learn ``task`` from its demos (but those named in ``exclude``); the update carries the next revision and
        the diff to the last model — or is the last update itself when the model did not change. Raises whatever
        the learner raises (LearnerError for unusable demos); nothing is stored then.
        """
        demos = [d for d in self.store.demos(task) if d.demo not in set(exclude)]
        if not demos:
            raise ValueError(f"task {task!r} has no demos")
        if self.learn_fn is not None:
            model: TaskModel = self.learn_fn(demos, progress=progress)
        else:
            cache = self.caches.setdefault(task, LearnCache())
            model = learn(demos, self.settings, progress=progress, cache=cache)
            cache.sweep()                 # keep only what this learn used (removed or replaced demos go)
        prev = self.latest(task)
        if prev is not None and same_model(prev.model, model):
            return prev          # nothing changed: no new revision, nothing stored, nothing to publish
        up = TaskModelUpdate(model=model, revision=(prev.revision + 1) if prev else 1,
                             diff=model_diff(prev.model if prev else None, model),
                             header=Header(source=self.source))
        self.store.save_update(up)
        with self._lock:
            self._latest[task] = up
        return up


class LearnerService:
    """The bus adapter around :class:`LearnerCore` (see the module docstring)."""

    def __init__(self, bus, core: LearnerCore, settings: ServiceSettings | None = None):
        self.bus = bus
        self.core = core
        self.st = settings or ServiceSettings()
        #: ("demo", Demo) | ("relearn", task); a burst (``batch_wait``) is handled, and learned, once
        self._queue = Worker("learner", self._handle, batch=True, batch_wait=self.st.batch_wait)
        self._pubs: dict[str, object] = {}
        self._last_progress: dict[str, float] = {}
        self._add_lock = threading.Lock()     #: the hand-over queryable and the worker both store demos
        self._stop = threading.Event()
        self._reconciler = threading.Thread(target=self._reconcile_loop, name="learner-reconcile", daemon=True)
        self.metrics = getattr(bus, "metrics", None)

    # -- bus side (thin) -------------------------------------------------------------------------------------
    def start(self) -> None:
        for task in self.core.start():
            self._queue.put(("relearn", task))
        for path, msg in self.core.store.problems:
            log.error("stored file skipped: %s: %s", path, msg)
            p = Path(path)
            if p.suffix == ".npz" and p.parent.name == "demos":
                try:
                    task, demo = topics.check_name("task", p.parent.parent.name), topics.check_name("demo", p.stem)
                except ValueError:
                    continue
                self._status(task, demo, "", "failed", f"stored demo file skipped: {msg}")
        self.bus.subscribe(topics.DEMO_TRAJECTORY, self._on_trajectory)
        self.bus.queryable(topics.LEARNER_DEMO, self._on_handover)
        self.bus.queryable(topics.TASK_MODEL, self._on_query)
        self.bus.queryable(topics.TASK_GRAPH, self._on_graph_query)
        self._queue.start()
        self._reconciler.start()

    def stop(self) -> None:
        self._stop.set()
        self._queue.stop(30)

    # -- delivery guarantee ----------------------------------------------------------------------------------
    def _on_handover(self, key: str, msg) -> object:
        """Ingest hands over a demo (``topics.LEARNER_DEMO``): acked once the demo is on disk, learned later on
        the worker. Detail: ``stored`` (new | replaced | unchanged), ``in_model`` (the latest model names it),
        ``duplicate_of`` (same content as another stored demo). A bad trajectory is refused (permanent)."""
        names = topics.LEARNER_DEMO.parse(key)
        if not isinstance(msg, DemoTrajectory):
            return ErrorReply(code="bad_request", message=f"{key}: expected a DemoTrajectory")
        if (msg.task, msg.demo) != (names["task"], names["demo"]):
            return ErrorReply(code="bad_request", message=f"{key}: message is for {msg.task}/{msg.demo}")
        try:
            d = Demo.from_message(msg)
            with self._add_lock:
                added = self.core.add(d)
        except TrajectoryError as e:
            return ErrorReply(code="refused", message=f"{key}: {e}")
        except OSError as e:   # a full disk here is transient: ingest retries
            return ErrorReply(code="internal", message=f"demo not stored: {e}")
        up = self.core.latest(d.task)
        in_model = up is not None and d.demo in up.model.demos
        stored, dup = added.status, ""
        if added.status == "duplicate":
            stored = "unchanged" if added.duplicate_of == d.demo else "duplicate"
            dup = "" if added.duplicate_of == d.demo else added.duplicate_of
        if stored in ("new", "replaced"):   # an unchanged demo not yet in a model is in a queued or running learn
            self._queue.put(("stored", (d, added)))   # (or in the re-learn of every task at start)
        return Ack(message=f"stored ({stored})", detail={"stored": stored, "in_model": in_model,
                                                         "revision": up.revision if up else 0,
                                                         **({"duplicate_of": dup} if dup else {})})

    def reconcile(self) -> list[str]:
        """Ask ingest (``topics.INGEST_RECONCILE``) to hand over every ready demo this learner lacks; the ids
        ingest re-sends (empty when ingest is not reachable)."""
        have = {t: self.core.store.names(t) for t in self.core.store.tasks()}
        try:
            rep = self.bus.request(topics.INGEST_RECONCILE, DemoInventory(have=have, header=Header(
                source=self.bus.instance)), timeout=self.st.reconcile_timeout_s)
        except (TimeoutError, RuntimeError, ValueError) as e:
            log.info("reconciliation with ingest skipped: %s", e)
            return []
        resent = list(rep.detail.get("resent", [])) if isinstance(rep, Ack) else []
        if resent:
            log.info("reconciliation: ingest hands over %d demos this learner lacked: %s", len(resent), resent)
            if self.metrics is not None:
                self.metrics.count("reconciled", len(resent))
        return resent

    def _reconcile_loop(self) -> None:
        """At start (once the bus declarations are out) and every ``reconcile_interval_s``."""
        first = True
        while not self._stop.wait(0.5 if first else self.st.reconcile_interval_s):
            first = False
            try:
                self.reconcile()
            except Exception:  # noqa: BLE001 - never kills the loop
                log.exception("reconciliation failed")

    def _on_trajectory(self, key: str, msg: DemoTrajectory) -> None:
        names = topics.DEMO_TRAJECTORY.parse(key)
        task, demo = names["task"], names["demo"]
        if (msg.task, msg.demo) != (task, demo):
            self._status(task, demo, "", "failed", f"{key}: message is for {msg.task}/{msg.demo}, not {task}/{demo}")
            return
        try:
            d = Demo.from_message(msg)
        except TrajectoryError as e:
            self._status(task, demo, "", "failed", str(e))
            return
        self._queue.put(("demo", d))

    def _on_query(self, key: str, req) -> object:
        task = topics.TASK_MODEL.parse(key)["task"]
        up = self.core.latest(task)
        if up is None:
            return ErrorReply(code="not_found", message=f"no model of task {task!r} yet (no demo learned)")
        return up

    def _on_graph_query(self, key: str, req) -> object:
        """The latest model's HMSR graph as SVG (rendered once per revision; the console shows it)."""
        task = topics.TASK_GRAPH.parse(key)["task"]
        up = self.core.latest(task)
        if up is None:
            return ErrorReply(code="not_found", message=f"no model of task {task!r} yet (no demo learned)")
        from .render import graph_svg
        return ModelGraph(task=task, revision=up.revision, svg=graph_svg(up.model, up.revision))

    def _status(self, task: str, demo: str, sha: str, stage: str, message: str = "") -> None:
        if stage == "failed":
            log.error("%s/%s: %s", task, demo, message)
            if self.metrics is not None:
                self.metrics.count("failures")
        try:
            self.bus.put(topics.DEMO_STATUS.key(task=task, demo=demo),
                         DemoStatus(task=task, demo=demo, sha256=sha, stage=stage, kind="trajectory", service="learner",
                                    message=message, header=Header(source=self.bus.instance)))
        except Exception:  # noqa: BLE001 - reporting must not kill the worker
            log.exception("could not publish the status of %s/%s", task, demo)

    def _progress(self, task: str) -> Callable[[str, float, float], None]:
        key = topics.PROGRESS.key(service="learner", task=task, job="model")

        def report(stage: str, done: float, total: float) -> None:
            now = time.monotonic()
            if done < total and now - self._last_progress.get(task, 0.0) < self.st.progress_interval:
                return
            self._last_progress[task] = now
            try:
                self.bus.put(key, Progress(job=task, stage=stage, done=float(done), total=float(total)), block=False)
            except Exception:  # noqa: BLE001
                log.exception("could not publish progress")
        return report

    def _publish(self, up: TaskModelUpdate) -> None:
        task = up.model.task
        if task not in self._pubs:
            self._pubs[task] = self.bus.publisher(topics.TASK_MODEL.key(task=task), block=True)
        self._pubs[task].put(up)

    # -- worker --------------------------------------------------------------------------------------------
    def _handle(self, batch: list[tuple[str, object]]) -> None:
        todo: dict[str, list[tuple[str, str, str]]] = {}   # task -> [(demo, sha, note)]
        for kind, item in batch:
            if kind == "relearn":
                todo.setdefault(item, [])
                continue
            if kind == "stored":   # handed over and stored already (acked)
                d, added = item
                todo.setdefault(d.task, []).append((d.demo, added.sha256, added.status))
                continue
            d: Demo = item
            try:
                with self._add_lock:
                    added = self.core.add(d)
            except (TrajectoryError, OSError) as e:
                self._status(d.task, d.demo, "", "failed", f"not stored: {e}")
                continue
            if added.status == "duplicate" and added.duplicate_of == d.demo:
                continue   # this very demo again (ingest's notice after a hand-over): stored and learned once
            if added.status == "duplicate":
                note = f"same content as demo {added.duplicate_of}; kept once"
                log.info("%s/%s: %s", d.task, d.demo, note)
                self._status(d.task, d.demo, added.sha256, "learned", note)
                continue
            log.info("%s/%s stored (%s)", d.task, d.demo, added.status)
            todo.setdefault(d.task, []).append((d.demo, added.sha256, added.status))
        for task, new in todo.items():
            if new:
                self._learn_new(task, new)
            else:
                self._learn_stored(task)

    def _learn_once(self, task: str, exclude=()) -> TaskModelUpdate:
        t0 = time.perf_counter()
        before = self.core.latest(task)
        up = self.core.relearn(task, progress=self._progress(task), exclude=exclude)
        if self.metrics is not None:
            self.metrics.observe("learn", time.perf_counter() - t0)
        if up is before:               # published only when the model changed
            log.info("%s unchanged after re-learning from %d demos in %.2f s: revision %d kept", task,
                     up.model.n_demos, time.perf_counter() - t0, up.revision)
            return up
        self._publish(up)
        log.info("%s revision %d from %d demos in %.2f s: %s", task, up.revision, up.model.n_demos,
                 time.perf_counter() - t0, describe(up.diff))
        return up

    def _learn_stored(self, task: str) -> None:
        """Start-up: re-learn from the stored demos. A changed model (e.g. a stored demo became unreadable) is a new
        revision; an unchanged one — or a failed re-learn — re-announces the stored latest update as it is."""
        stored = self.core.latest(task)
        try:
            up = self._learn_once(task)
        except Exception as e:  # noqa: BLE001
            log.error("re-learning %s from its stored demos failed: %s", task, e)
            up = stored
        if up is not None and up is stored:
            self._publish(up)

    def _learn_new(self, task: str, new: list[tuple[str, str, str]]) -> None:
        """Learn with the new demos; if that fails, add them one at a time and reject (move to ``rejected/``)
        each one the learner cannot use with the others — the others' models still get published."""
        try:
            up = self._learn_once(task)
        except Exception as e:  # noqa: BLE001 - LearnerError or a learner bug: find the culprit, keep running
            if len(new) == 1:
                self._reject(task, new[0], e)
                return
            log.warning("learning %s with %d new demos failed (%s); adding them one at a time", task, len(new), e)
            pending = [n[0] for n in new]
            for i, item in enumerate(new):
                try:
                    up = self._learn_once(task, exclude=pending[i + 1:])
                except Exception as e1:  # noqa: BLE001
                    self._reject(task, item, e1)
                else:
                    self._status(task, item[0], item[1], "learned", f"model revision {up.revision}")
            return
        for demo, sha, _ in new:
            self._status(task, demo, sha, "learned", f"model revision {up.revision}")

    def _reject(self, task: str, item: tuple[str, str, str], err: Exception) -> None:
        demo, sha, _ = item
        msg = f"learning {task} with demo {demo} failed: {err}"
        try:
            where = self.core.store.reject(task, demo, msg)
        except OSError as e:
            log.error("could not move %s/%s aside: %s", task, demo, e)
            where = None
        self._status(task, demo, sha, "failed", msg + (f" (demo kept in {where})" if where else ""))


def start(bus, root=None, settings: ServiceSettings | None = None,
          learner_settings: Settings | None = None) -> Callable[[], None]:
    """Start the learner service on ``bus`` (store under ``BIKVIL_DATA_DIR/learner``); returns its stop function.

    Settings not given are read by ``Settings.load()`` (``BIKVIL_LEARNER_*``, ``BIKVIL_LEARNER_SETTINGS``)."""
    st = learner_settings or Settings.load()
    core = LearnerCore(DemoStore(root or data_dir() / "learner"), source=bus.instance, settings=st)
    svc = LearnerService(bus, core, settings or st.service)
    svc.start()
    return svc.stop
