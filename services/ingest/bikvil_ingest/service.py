"""The ingest service: accepts uploads, stores them, feeds perception and assembles trajectories.

It binds the pure parts (validate, store, frames, pipeline) to the bus. One worker (``bikvil_shared.worker``) does the slow work
(publishing frames, assembling) in order, so uploads are answered at once. Bus callbacks only record results
and queue work.
"""
from __future__ import annotations

import logging
import threading
import time

from bikvil_proto import Header, Progress, decode, encode
from bikvil_proto.codec import DecodeError
from bikvil_proto.demo import DemoStatus
from bikvil_proto.model import TaskModelUpdate
from bikvil_proto.perception import HandTracks, ObjectTracks
from bikvil_shared import topics, trajectory
from bikvil_shared.bus import Bus
from bikvil_shared.worker import Worker

from . import bundles, frames, pipeline, recordings, stages, trust
from .auth import ensure_token
from .errors import IngestError, bad
from .settings import IngestSettings
from .store import DemoRecord, DemoStore
from .validate import check_upload

log = logging.getLogger("bikvil.ingest")


class IngestService:
    """Ingest bound to a bus (``bus=None`` runs without publishing, e.g. to inspect a data dir)."""

    def __init__(self, settings: IngestSettings, bus: Bus | None):
        self.settings = settings
        self.bus = bus
        self.store = DemoStore(settings.store_dir)
        self.auth = ensure_token(settings)   # HTTP and DemoUpload.token (a token is generated when none is set)
        for p in self.store.load_problems:
            log.warning("store: %s", p)
        self.models: dict[str, TaskModelUpdate] = {}
        for task, data in self.store.models().items():
            try:
                self.models[task] = decode(data, TaskModelUpdate)
            except DecodeError as e:
                log.warning("stored model of %s unreadable: %s", task, e)
        #: the slow work (sending frames, assembling), in order, on one thread: ("resume" | "assemble", demo id)
        self._jobs = Worker("ingest", self._do, on_error=self._job_failed)
        self.started = time.time()
        from bikvil_shared.metrics import Metrics
        self.metrics = bus.metrics if bus is not None else Metrics("ingest", "local")
        self.retry = stages.RetryPolicy(settings.retry_base_s, settings.retry_factor, settings.retry_cap_s,
                                        settings.max_attempts)
        self._queued: set[str] = set()      #: demos with a "resume" job queued (the ticker adds no second one)
        self._tick_stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick, name="ingest-deadlines", daemon=True)
        self._sent_at: dict[str, float] = {}   #: demo → monotonic time its frames / trajectory went out
        self._busy_at: dict[str, float] = {}   #: demo → Unix time tracking or handpose last reported progress on it

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        if self.bus is not None:
            self.bus.subscribe(topics.DEMO_OBJECTS, self._on_objects)
            self.bus.subscribe(topics.DEMO_HANDS, self._on_hands)
            self.bus.subscribe(topics.TASK_MODEL, self._on_model)
            self.bus.subscribe(topics.DEMO_STATUS, self._on_status)
            for svc in pipeline.PERCEPTION_SERVICES:   # perception's progress on a demo extends its deadline
                self.bus.subscribe(topics.PROGRESS.all(service=svc), self._on_perception_progress)
            self.bus.queryable(topics.INGEST_UPLOAD, self._on_upload_query)
            self.bus.queryable(topics.INGEST_RECONCILE, self._on_reconcile)
            self.bus.watch_alive(self._on_alive, history=False)
        self._jobs.start()
        if self.settings.republish_on_start:
            for rec in list(self.store.demos.values()):
                if rec.stage not in ("learned", "failed"):
                    self._queue_resume(rec.id)
        self._ticker.start()

    def stop(self) -> None:
        self._tick_stop.set()
        self._jobs.stop(10)

    def _queue_resume(self, did: str) -> None:
        if did not in self._queued:
            self._queued.add(did)
            self._jobs.put(("resume", did))

    def _tick(self) -> None:
        """Resume every demo whose hand-over deadline passed (:func:`stages.due_demos`)."""
        while not self._tick_stop.wait(self.settings.retry_tick_s):
            try:
                now = time.time()
                for did in stages.due_demos(list(self.store.demos.values()), now):
                    rec = self.store.get(did)
                    busy = max(self._busy_at.get(did, -1e18), self._busy_at.get("", -1e18))
                    if rec is None or (stages.STAGE_OF.get(rec.stage) == stages.PERCEPTION
                                       and now - busy < self.settings.perception_deadline_s):
                        continue   # perception is still working (on it, or on the demos before it)
                    if did not in self._queued:
                        log.info("demo %s: deadline of stage %s passed, resuming", did, rec.stage if rec else "?")
                        if rec is not None:
                            rec.due = 0.0   # in memory: not due again until the resumed attempt sets its deadline
                        self._queue_resume(did)
            except Exception:  # noqa: BLE001 - the ticker never dies
                log.exception("deadline check failed")

    def queued(self) -> int:
        """Jobs (frame sending, assembling) not finished yet."""
        return self._jobs.pending()

    # -- uploads ----------------------------------------------------------------------------------
    def upload(self, task: str | None, filename: str, data: bytes, token: str | None,
               fields: dict | None = None) -> tuple[DemoRecord, bool]:
        """Validate and store an upload; (record, duplicate). Raises IngestError (4xx) naming the problem.
        A camera recording is converted into a bundle first (``fields``: its form fields, see recordings.py)."""
        self.auth.check_token(token, "upload")
        rec_sha = None
        if recordings.is_recording(data):
            data, rec_sha = recordings.to_bundle(task, filename, data, fields, self.settings)
        c = check_upload(task, filename, data, self.settings)
        c.sha256 = rec_sha or c.sha256
        with self.store.lock:
            old = self.store.find_by_sha(c.sha256)
            if old is not None:
                if old.task != c.task:
                    raise bad("duplicate_other_task", f"{c.filename}: this file is already stored as demo {old.id} "
                              f"of task {old.task!r}", "file", status=409)
                return old, True
            rec = DemoRecord(id=c.sha256[:12], task=c.task, sha256=c.sha256, kind=c.kind, filename=c.filename,
                             size=c.size, name=c.name, n_frames=c.n_frames, objects=c.objects, hands=c.hands,
                             has_hand_keypoints=c.has_hand_keypoints)
            rec.messages.append(f"accepted {c.kind} {c.filename} ({c.size} bytes, {c.n_frames} frames)")
            self.store.add(rec, data)
        log.info("accepted %s %s of task %s as %s", c.kind, c.filename, c.task, rec.id)
        self._status(rec)
        self._queue_resume(rec.id)
        return rec, False

    def _on_upload_query(self, key: str, req):
        from bikvil_proto import Ack, ErrorReply
        from bikvil_proto.demo import DemoUpload
        if not isinstance(req, DemoUpload):
            return ErrorReply(code="bad_request", message=f"{key}: expected a DemoUpload payload "
                              f"(demo.upload.v1), got {type(req).__name__ if req is not None else 'nothing'}")
        try:
            rec, dup = self.upload(req.task, req.filename, req.data, req.token or None)
        except IngestError as e:
            return ErrorReply(code=e.code, message=e.message)
        return Ack(message="duplicate: already stored" if dup else "accepted",
                   detail={"demo": rec.id, "sha256": rec.sha256, "task": rec.task, "kind": rec.kind,
                           "duplicate": dup, "stage": rec.stage})

    def _on_reconcile(self, key: str, req):
        """The learner lists the demos it holds (DemoInventory): every demo whose trajectory is ready here but
        is missing there is handed over again (a learned one goes back to ``trajectory``)."""
        from bikvil_proto import Ack, ErrorReply
        from bikvil_proto.demo import DemoInventory
        if not isinstance(req, DemoInventory):
            return ErrorReply(code="bad_request", message=f"{key}: expected a DemoInventory (demo.inventory.v1)")
        resent = []
        for rec in list(self.store.demos.values()):
            ready = rec.stage in ("trajectory", "learned") and (
                rec.kind == "trajectory" or self.store.get_result(rec.id, "trajectory.npz") is not None)
            if not ready or rec.id in set(req.have.get(rec.task, ())):
                continue
            if rec.stage == "learned":
                self._status(self.store.update(rec.id, stage="trajectory", message="the learner lacks this demo "
                                               "(reconciliation): handing it over again"))
            resent.append(rec.id)
            self._queue_resume(rec.id)
        if resent:
            log.info("reconciliation: the learner lacks %d demos, handing them over: %s", len(resent), resent)
            self.metrics.count("reconciled", len(resent))
        return Ack(message=f"{len(resent)} demos handed over again", detail={"resent": sorted(resent)})

    def republish(self, demo_id: str) -> DemoRecord:
        rec = self.store.get(demo_id)
        if rec is None:
            raise IngestError(404, "not_found", f"no demo {demo_id!r}", "id")
        with self.store.lock:
            rec.attempts.clear()   # asked for explicitly: a fresh round of attempts
        self.store.schedule(rec.id, 0.0)
        self._queue_resume(rec.id)
        return rec

    # -- queries ----------------------------------------------------------------------------------
    def demo_json(self, demo_id: str) -> dict:
        rec = self.store.get(demo_id)
        if rec is None:
            raise IngestError(404, "not_found", f"no demo {demo_id!r} (GET /v1/tasks lists the demos)", "id")
        return rec.to_json()

    def tasks_json(self) -> list[dict]:
        out = []
        tasks = self.store.tasks()
        for task in sorted(set(tasks) | set(self.models)):
            m = self.models.get(task)
            out.append({"task": task, "model_revision": m.revision if m else None,
                        "demos": [{"id": r.id, "stage": r.stage, "kind": r.kind, "filename": r.filename}
                                  for r in tasks.get(task, [])]})
        return out

    def model(self, task: str) -> TaskModelUpdate | None:
        topics.check_name("task", task)
        m = self.models.get(task)
        if m is None and self.bus is not None:
            try:
                key = topics.TASK_MODEL.key(task=task)
                m = self.bus.request(key, None, TaskModelUpdate, timeout=self.settings.model_query_timeout_s)
                self._on_model(key, m)
            except (TimeoutError, RuntimeError, DecodeError) as e:
                log.info("no model for %s: %s", task, e)
                return None
        return m

    # -- bus callbacks ----------------------------------------------------------------------------
    def _demo_of(self, msg, what: str) -> DemoRecord | None:
        rec = self.store.get(msg.demo)
        if rec is None or rec.task != msg.task:
            log.warning("%s for unknown demo %s/%s ignored", what, msg.task, msg.demo)
            return None
        return rec

    def _on_objects(self, key: str, msg: ObjectTracks) -> None:
        rec = self._demo_of(msg, "ObjectTracks")
        if rec is None or rec.kind != "bundle":
            return
        self.store.put_result(rec.id, "objects.msgpack", encode(msg))
        self.store.update(rec.id, done="tracking", message="tracking result in")
        self._jobs.put(("assemble", rec.id))

    def _on_hands(self, key: str, msg: HandTracks) -> None:
        rec = self._demo_of(msg, "HandTracks")
        if rec is None or rec.kind != "bundle":
            return
        if ("handpose" in rec.stages_done and rec.has_hand_keypoints) or msg.header.source == self.bus.instance:
            return  # our own pass-through (or re-send of a stored result) coming back
        self.store.put_result(rec.id, "hands.msgpack", encode(msg))
        self.store.update(rec.id, done="handpose", message="hand result in")
        self._jobs.put(("assemble", rec.id))

    #: stages whose demos are re-sent when a service of that kind (re)appears on the bus
    RESEND_ON = {"tracking": ("accepted", "tracking", "handpose"), "handpose": ("accepted", "tracking", "handpose"),
                 "learner": ("trajectory",)}

    def _on_alive(self, service: str, instance: str, alive: bool) -> None:
        """A perception service or the learner (re)started: what it may have missed is sent again, so a
        kill -9 or a restart loses no demo (a duplicate is harmless: results are stored by demo id)."""
        stages = self.RESEND_ON.get(service)
        if not alive or not stages:
            return
        for rec in list(self.store.demos.values()):
            if rec.stage in stages:
                log.info("%s %s appeared: re-sending demo %s (at %s)", service, instance, rec.id, rec.stage)
                self._queue_resume(rec.id)

    def _on_status(self, key: str, msg: DemoStatus) -> None:
        """Another service giving up on a demo (DemoStatus stage="failed": tracking, handpose, the learner) fails
        it here, in the demo's record, with that service's reason."""
        if msg.stage != "failed" or msg.header.source == self.bus.instance:
            return
        rec = self.store.get(msg.demo)
        if rec is None or rec.task != msg.task or rec.stage in ("learned", "failed"):
            return
        why = trust.failure_problem(msg, rec)
        if why:
            log.warning("refused a failure of demo %s/%s: %s", msg.task, msg.demo, why)
            return
        self._fail(rec.id, f"{msg.service or msg.header.source or 'a service'} failed: {msg.message}")

    def _on_model(self, key: str, msg: TaskModelUpdate) -> None:
        task = msg.model.task
        old = self.models.get(task) if isinstance(task, str) else None
        why = trust.model_problem(key, msg, old, self.settings.max_revision_step)
        if why:
            log.warning("refused a model update on %s (revision %d from %r): %s", key, msg.revision,
                        msg.header.source, why)
            return
        if trust.is_repeat(msg, old):
            return
        self.models[task] = msg
        self.store.put_model(task, encode(msg))
        ours = {r.id for r in self.store.tasks().get(task, [])}
        for did in pipeline.learned_demos(msg.model.demos, ours):
            rec = self.store.get(did)
            if rec and rec.stage != "learned":
                self.store.schedule(did, 0.0)
                self._status(self.store.update(did, stage="learned", done="trajectory",
                                               message=f"in task model revision {msg.revision}"))

    # -- work -------------------------------------------------------------------------------------
    def _on_perception_progress(self, key: str, msg: Progress) -> None:
        now = time.time()
        self._busy_at[topics.PROGRESS.parse(key)["job"]] = now
        self._busy_at[""] = now   # perception is working through its queue: demos queued behind wait too

    def _do(self, job: tuple[str, str]) -> None:
        kind, did = job
        if kind == "resume":
            self._queued.discard(did)
        rec = self.store.get(did)
        if rec is None:
            return
        if kind == "resume":
            self._resume(rec)
        elif kind == "assemble":
            self._assemble(rec)

    def _job_failed(self, job: tuple[str, str], e: BaseException) -> None:
        """A bad demo must not stop the worker: it fails, with the reason."""
        log.error("job %s failed", job, exc_info=e)
        if self.store.get(job[1]):
            self._fail(job[1], f"{type(e).__name__}: {e}")

    def _fail(self, did: str, message: str) -> None:
        self.metrics.count("failures")
        self.store.schedule(did, 0.0)
        self._status(self.store.update(did, stage="failed", message=message))

    def _resume(self, rec: DemoRecord) -> None:
        if rec.kind == "trajectory":
            d = trajectory.load(self.store.blob(rec), where=rec.filename)
            d.task, d.demo = rec.task, rec.id  # the upload names the task; ingest names the demo
            self._publish_trajectory(rec, d)
            return
        if pipeline.waiting_stage(rec.stages_done) is None:
            stored = self.store.get_result(rec.id, "trajectory.npz")
            if stored and rec.stage == "trajectory":   # assembled already: send it to the learner again
                self._publish_trajectory(rec, trajectory.load(stored, where=f"{rec.id}/trajectory.npz"))
                return
            self._assemble(rec)
            return
        self._publish_frames(rec)

    def _publish_frames(self, rec: DemoRecord) -> None:
        b = bundles.open_checked(self.store.blob_path(rec), rec.filename)
        try:
            self._send_bundle(rec, b)
        finally:
            b.close()

    def _send_bundle(self, rec: DemoRecord, b) -> None:
        s = self.settings
        n = bundles.frame_count(b)
        p = frames.plan(n, bundles.fps(b), bundles.camera(b), s.frame_step, s.max_frames, s.max_width)
        kp = bundles.hand_keypoints(b, rec.filename)
        if kp and "handpose" not in rec.stages_done:
            ht = pipeline.hand_tracks_from_keypoints(rec.task, rec.id, kp, p.indices, bundles.fps(b))
            self.store.put_result(rec.id, "hands.msgpack", encode(ht))
            rec = self.store.update(rec.id, done="handpose", message="hand keypoints from the bundle")
            if self.bus is not None:
                self.bus.put(topics.DEMO_HANDS.key(task=rec.task, demo=rec.id), ht)
        elif "handpose" in rec.stages_done and self.bus is not None:
            # frames re-sent with hands_given (handpose skips them): a (re)started tracking gets the stored hands
            stored = self.store.get_result(rec.id, "hands.msgpack")
            if stored:
                ht = decode(stored, HandTracks)
                ht.header = Header(source=self.bus.instance)
                self.bus.put(topics.DEMO_HANDS.key(task=rec.task, demo=rec.id), ht)
        stage = pipeline.waiting_stage(rec.stages_done) or "trajectory"
        if not self._may_attempt(rec, stages.PERCEPTION, "no tracking/handpose result within "
                                 f"{self.settings.perception_deadline_s:.0f} s of sending the frames"):
            return
        rec = self.store.schedule(rec.id, time.time() + self.settings.perception_deadline_s, stages.PERCEPTION)
        rec = self.store.update(rec.id, stage=stage, message=f"sending {len(p.indices)} frames "
                                f"(step {p.step}, {p.camera.width}x{p.camera.height}), attempt "
                                f"{rec.attempts[stages.PERCEPTION]}")
        self._sent_at[rec.id] = time.monotonic()
        self._status(rec)
        if self.bus is None:
            return
        t0 = time.monotonic()
        key = topics.DEMO_FRAMES.key(task=rec.task, demo=rec.id)
        prog_key = topics.PROGRESS.key(service="ingest", task=rec.task, job=rec.id)
        sent = 0
        for fb in frames.batches(rec.task, rec.id, p, bundles.iter_frames(b, n, p.step, rec.filename),
                                 bundles.object_names(b), bundles.categories(b), rec.hands, s.batch_frames,
                                 hands_given="handpose" in rec.stages_done, rgb_encoding=s.rgb_encoding,
                                 jpeg_quality=s.jpeg_quality):
            self.bus.put(key, fb, block=True)
            sent += len(fb.rgb)
            self.bus.put(prog_key, Progress(job=rec.id, stage="frames", done=sent, total=len(p.indices),
                                            message=f"{rec.task}/{rec.id}"), block=False)
        self.metrics.observe("frames", time.monotonic() - t0)

    def _assemble(self, rec: DemoRecord) -> None:
        if pipeline.waiting_stage(rec.stages_done) is not None:
            self._status(self.store.update(rec.id, stage=pipeline.waiting_stage(rec.stages_done)))
            return
        if self.store.result_is_newest(rec.id, "trajectory.npz", ("objects.msgpack", "hands.msgpack")) \
                and rec.stage in ("trajectory", "learned"):
            return  # already assembled from these very results (a second job for the same results)
        try:
            objs = decode(self.store.get_result(rec.id, "objects.msgpack") or b"", ObjectTracks)
            hands = decode(self.store.get_result(rec.id, "hands.msgpack") or b"", HandTracks)
        except DecodeError as e:
            self._fail(rec.id, f"stored perception result unreadable: {e}")
            return
        try:
            with bundles.open_checked(self.store.blob_path(rec), rec.filename) as b:
                cats = bundles.categories(b)
        except IngestError:
            cats = {}
        try:
            d = pipeline.assemble(rec.task, rec.id, objs, hands, cats)
        except trajectory.TrajectoryError as e:
            self._fail(rec.id, f"perception results do not form a valid trajectory: {e}")
            return
        self.store.put_result(rec.id, "trajectory.npz", trajectory.to_bytes(d))
        if rec.id in self._sent_at:
            self.metrics.observe("perception", time.monotonic() - self._sent_at.pop(rec.id))
        self._publish_trajectory(rec, d)

    def _may_attempt(self, rec: DemoRecord, stage: str, why: str) -> bool:
        """False (and the demo failed) once ``stage`` used up its attempts; a further attempt is a retry."""
        n = rec.attempts.get(stage, 0)
        if n >= self.retry.max_attempts:
            self._fail(rec.id, f"{stage} gave up after {n} attempts: {why}")
            return False
        if n:
            self.metrics.count("retries", stage=stage)
        return True

    def _publish_trajectory(self, rec: DemoRecord, d: trajectory.Demo) -> None:
        """Hand the trajectory to the learner by an acknowledged query (:data:`topics.LEARNER_DEMO`); the learner
        acks once the demo is on its disk. A transient failure is retried with backoff (the deadline ticker), a
        permanent one fails the demo with the learner's reason (:mod:`bikvil_ingest.stages`)."""
        first = rec.stage != "trajectory"
        rec = self.store.update(rec.id, stage="trajectory", done="trajectory" if rec.kind == "trajectory" else None,
                                message=f"trajectory ready ({d.T} steps, objects {sorted(d.points)}, "
                                        f"hands {sorted(d.hands)})" if first else None)
        if first:
            self._status(rec)
        if self.bus is None:
            return
        # a notice for observers (the main job, recorders); the learner stores a demo once, whichever comes first
        self.bus.put(topics.DEMO_TRAJECTORY.key(task=rec.task, demo=rec.id), d.to_message())
        n = rec.attempts.get(stages.LEARNER, 0)
        if n:
            self.metrics.count("retries", stage=stages.LEARNER)
        rec = self.store.schedule(rec.id, time.time() + self.settings.handover_timeout_s + 1.0, stages.LEARNER)
        attempt = rec.attempts[stages.LEARNER]
        t0 = time.monotonic()
        try:
            reply = self.bus.request(topics.LEARNER_DEMO.key(task=rec.task, demo=rec.id), d.to_message(),
                                     timeout=self.settings.handover_timeout_s)
            out = stages.classify(reply)
        except (TimeoutError, RuntimeError, DecodeError, OSError) as e:
            out = stages.classify(error=e)
        self.metrics.observe("learner_handover", time.monotonic() - t0)
        if out.kind == "ok":
            detail = out.detail or {}
            self.store.schedule(rec.id, time.time() + self.settings.learn_deadline_s)
            if detail.get("in_model") or detail.get("duplicate_of"):
                why = (f"same content as demo {detail['duplicate_of']}" if detail.get("duplicate_of")
                       else f"already in the learner's model (revision {detail.get('revision')})")
                self.store.schedule(rec.id, 0.0)
                self._status(self.store.update(rec.id, stage="learned", message=why))
                return
            self._status(self.store.update(rec.id, message=f"learner stored the trajectory (attempt {attempt}; "
                                           f"{detail.get('stored', 'stored')}), waiting for its model"))
            return
        wait, msg = stages.after_failure(stages.LEARNER, attempt, out, self.retry)
        log.warning("demo %s: %s", rec.id, msg)
        if wait is None:
            self._fail(rec.id, msg)
            return
        self.metrics.count("transient_failures", stage=stages.LEARNER)
        self.store.schedule(rec.id, time.time() + wait)
        self._status(self.store.update(rec.id, message=msg))

    def _status(self, rec: DemoRecord) -> None:
        if self.bus is None:
            return
        msg = DemoStatus(task=rec.task, demo=rec.id, sha256=rec.sha256, stage=rec.stage, kind=rec.kind,
                         message=rec.messages[-1] if rec.messages else "", stages_done=list(rec.stages_done),
                         header=Header(source=self.bus.instance))
        try:
            self.bus.put(topics.DEMO_STATUS.key(task=rec.task, demo=rec.id), msg)
        except Exception:
            log.exception("status of %s not published", rec.id)

