"""Durable, content-addressed storage of accepted demos and their pipeline results.

Layout under ``<data>/ingest/``::

    index.json                   every demo record (rewritten atomically on each change)
    blobs/<sha256>.zip|.npz      the uploaded file, stored once per content
    results/<demo>/objects.msgpack, hands.msgpack   perception results (ObjectTracks, HandTracks)
    results/<demo>/trajectory.npz                   the assembled trajectory
    models/<task>.msgpack        the latest TaskModelUpdate seen from the learner

Every write goes to a temporary file in the same folder, is fsynced and renamed over the target, so a crash
leaves either the old or the new file, never half of one. On start the index is reloaded.

A full disk (ENOSPC, a quota, a file size limit) is :class:`StorageFull` (HTTP 507): the write that failed
leaves nothing behind (the temporary file is removed, a new blob is deleted again) and the record or change
is undone in memory as on disk, so a retry later is taken as new. Names that become path components (task,
demo id, result name) are checked with :func:`bikvil_shared.topics.check_name` first.
"""
from __future__ import annotations

import copy
import errno
import json
import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from bikvil_shared.files import atomic_write
from bikvil_shared.topics import check_name

from .errors import IngestError

STAGES = ("accepted", "tracking", "handpose", "trajectory", "learned", "failed")
#: errors meaning "no room": a full disk, a quota, the process's file size limit (RLIMIT_FSIZE)
FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class StorageFull(IngestError):
    """The data volume is full: 507, nothing of the failed write kept, the message names no server path."""

    def __init__(self, what: str):
        super().__init__(507, "insufficient_storage", f"the server has no room to store {what}; nothing was "
                         "stored, try again once space is freed", "")


def _full(e: OSError) -> bool:
    return e.errno in FULL


@dataclass
class DemoRecord:
    """One accepted demo. ``id`` is the first 12 hex digits of the file's SHA-256."""

    id: str
    task: str
    sha256: str
    kind: str                     # bundle | trajectory
    filename: str
    size: int
    stage: str = "accepted"
    stages_done: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    name: str = ""
    n_frames: int = 0
    objects: list[str] = field(default_factory=list)
    hands: list[str] = field(default_factory=list)
    has_hand_keypoints: bool = False
    #: hand-over attempts per stage ("perception", "learner") and the Unix time the current one must be done by
    attempts: dict[str, int] = field(default_factory=dict)
    due: float = 0.0
    created: float = field(default_factory=time.time)
    updated: float = field(default_factory=time.time)

    @property
    def blob_name(self) -> str:
        return f"{self.sha256}.{'npz' if self.kind == 'trajectory' else 'zip'}"

    def to_json(self) -> dict:
        return asdict(self)




class DemoStore:
    """The index of demos plus blobs and results on disk; thread-safe."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.lock = threading.RLock()
        for sub in ("blobs", "results", "models"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.demos: dict[str, DemoRecord] = {}
        self.load_problems: list[str] = []
        self._load()

    # -- index ------------------------------------------------------------------------------------
    @property
    def index_path(self) -> Path:
        return self.root / "index.json"

    def _load(self) -> None:
        if not self.index_path.exists():
            return
        try:
            raw = json.loads(self.index_path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            # keep the broken index aside, never overwrite it silently
            aside = self.index_path.with_suffix(f".broken-{int(time.time())}.json")
            os.replace(self.index_path, aside)
            self.load_problems.append(f"{self.index_path}: unreadable ({e}); moved to {aside.name}")
            return
        for did, rec in raw.get("demos", {}).items():
            try:
                r = DemoRecord(**rec)
            except TypeError as e:
                self.load_problems.append(f"index.json: demo {did}: {e}")
                continue
            if not (self.root / "blobs" / r.blob_name).exists():
                self.load_problems.append(f"index.json: demo {did}: blob {r.blob_name} is missing")
                continue
            self.demos[did] = r

    def _save(self) -> None:
        body = {"version": 1, "demos": {k: v.to_json() for k, v in sorted(self.demos.items())}}
        atomic_write(self.index_path, json.dumps(body, indent=1).encode())

    # -- demos ------------------------------------------------------------------------------------
    def find_by_sha(self, sha256: str) -> DemoRecord | None:
        with self.lock:
            return self.demos.get(sha256[:12])

    def add(self, rec: DemoRecord, data: bytes) -> DemoRecord:
        """Store the blob (once per content) and the record; returns the stored record. StorageFull when the
        disk is full: then neither the blob nor the record is kept."""
        check_name("demo", rec.id)
        with self.lock:
            blob = self.root / "blobs" / rec.blob_name
            new_blob = not blob.exists()
            try:
                if new_blob:
                    atomic_write(blob, data)
                self.demos[rec.id] = rec
                self._save()
            except OSError as e:
                self.demos.pop(rec.id, None)
                if new_blob:
                    blob.unlink(missing_ok=True)
                if _full(e):
                    raise StorageFull(f"the upload ({len(data)} bytes)") from None
                raise
            return rec

    def get(self, demo_id: str) -> DemoRecord | None:
        with self.lock:
            return self.demos.get(demo_id)

    def update(self, demo_id: str, stage: str | None = None, done: str | None = None,
               message: str | None = None) -> DemoRecord:
        """Change a demo's stage, add a done stage and/or a message, and persist."""
        with self.lock:
            r = self.demos[demo_id]
            before = copy.deepcopy(r)
            if stage is not None:
                if stage not in STAGES:
                    raise ValueError(f"unknown stage {stage!r}")
                r.stage = stage
            if done and done not in r.stages_done:
                r.stages_done.append(done)
            if message:
                r.messages.append(message)
                del r.messages[:-50]
            r.updated = time.time()
            try:
                self._save()
            except OSError as e:   # undo in memory what could not be kept on disk
                self.demos[demo_id] = before
                if _full(e):
                    raise StorageFull(f"the state of demo {demo_id}") from None
                raise
            return r

    def schedule(self, demo_id: str, due: float, attempt_of: str = "") -> DemoRecord:
        """Persist the demo's deadline ``due`` (Unix s; 0: none) and, with ``attempt_of``, one more attempt at
        that hand-over stage (:mod:`bikvil_ingest.stages`)."""
        with self.lock:
            r = self.demos[demo_id]
            before = copy.deepcopy(r)
            r.due = float(due)
            if attempt_of:
                r.attempts[attempt_of] = r.attempts.get(attempt_of, 0) + 1
            try:
                self._save()
            except OSError as e:
                self.demos[demo_id] = before
                if _full(e):
                    raise StorageFull(f"the state of demo {demo_id}") from None
                raise
            return r

    def blob(self, rec: DemoRecord) -> bytes:
        return (self.root / "blobs" / rec.blob_name).read_bytes()

    def blob_path(self, rec: DemoRecord) -> Path:
        return self.root / "blobs" / rec.blob_name

    def tasks(self) -> dict[str, list[DemoRecord]]:
        with self.lock:
            out: dict[str, list[DemoRecord]] = {}
            for r in sorted(self.demos.values(), key=lambda r: r.created):
                out.setdefault(r.task, []).append(r)
            return out

    # -- results ----------------------------------------------------------------------------------
    def result_path(self, demo_id: str, name: str) -> Path:
        return self.root / "results" / check_name("demo", demo_id) / check_name("result", name)

    def put_result(self, demo_id: str, name: str, data: bytes) -> None:
        try:
            atomic_write(self.result_path(demo_id, name), data)
        except OSError as e:
            if _full(e):
                raise StorageFull(f"the {name} of demo {demo_id}") from None
            raise

    def get_result(self, demo_id: str, name: str) -> bytes | None:
        p = self.result_path(demo_id, name)
        return p.read_bytes() if p.exists() else None

    def result_is_newest(self, demo_id: str, name: str, inputs: tuple[str, ...]) -> bool:
        """True when result ``name`` exists and was written after every one of ``inputs``."""
        p = self.result_path(demo_id, name)
        if not p.exists():
            return False
        t = p.stat().st_mtime_ns
        return all(not self.result_path(demo_id, i).exists() or self.result_path(demo_id, i).stat().st_mtime_ns < t
                   for i in inputs)

    # -- models -----------------------------------------------------------------------------------
    def put_model(self, task: str, data: bytes) -> None:
        """Keep a task's latest model as ``models/<task>.msgpack`` (``task`` checked: it names the file)."""
        try:
            atomic_write(self.root / "models" / f"{check_name('task', task)}.msgpack", data)
        except OSError as e:
            if _full(e):
                raise StorageFull(f"the model of task {task}") from None
            raise

    def models(self) -> dict[str, bytes]:
        return {p.stem: p.read_bytes() for p in sorted((self.root / "models").glob("*.msgpack"))}
