"""The learner's durable demo store: every demo of every task, one trajectory ``.npz`` per demo.

Layout under ``BIKVIL_DATA_DIR/learner/``::

    <task>/demos/<demo>.npz        the demo (trajectory format, bikvil_shared.trajectory)
    <task>/model.msgpack           the latest TaskModelUpdate (so revisions keep counting after a restart)
    <task>/rejected/<demo>.npz     a demo the learner could not use together with the others (kept, not lost),
    <task>/rejected/<demo>.txt     ... and why
    <task>/history/<demo>-<hash>.npz  an earlier version of a demo that was sent again with new content

Writes are atomic (temporary file in the same folder, fsync, rename, fsync of the folder), so a crash leaves
either the old or the new file, never half of one. Demos are deduplicated by a content hash of their arrays
(the same demo sent twice, or under another name, is stored once). A file that cannot be read on start-up is
reported in :attr:`DemoStore.problems` and skipped; it never stops the store.
"""
from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bikvil_proto import decode, encode
from bikvil_proto.codec import DecodeError
from bikvil_proto.model import TaskModelUpdate
from bikvil_shared import trajectory
from bikvil_shared.topics import check_name
from bikvil_shared.trajectory import Demo, TrajectoryError
from bikvil_shared.files import atomic_write

log = logging.getLogger("bikvil.learner.store")


def content_hash(d: Demo) -> str:
    """sha256 over the demo's arrays and categories (names of the task and demo left out)."""
    h = hashlib.sha256()

    def arr(tag: str, a: np.ndarray) -> None:
        a = np.ascontiguousarray(a, dtype=np.float32 if tag != "time" else np.float64)
        h.update(f"{tag}|{a.shape}|".encode())
        h.update(a.tobytes())

    arr("time", d.time)
    for group in ("points", "hands", "canonical"):
        for k in sorted(getattr(d, group)):
            arr(f"{group}/{k}", getattr(d, group)[k])
    h.update(repr(sorted(d.categories.items())).encode())
    return h.hexdigest()




@dataclass
class Added:
    """Result of :meth:`DemoStore.add`: ``status`` new | replaced | duplicate; ``duplicate_of`` the stored name."""

    status: str
    sha256: str
    duplicate_of: str = ""


@dataclass
class _Task:
    demos: dict[str, Demo] = field(default_factory=dict)
    hashes: dict[str, str] = field(default_factory=dict)   # demo name -> content hash


class DemoStore:
    """Demos per task, on disk and in memory. Not thread-safe: one owner thread (the learner's worker)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._tasks: dict[str, _Task] = {}
        #: (path, message) of every file that could not be read
        self.problems: list[tuple[str, str]] = []

    # -- reading ---------------------------------------------------------------------------------------------
    def load(self) -> list[str]:
        """Read every stored demo from disk (bad files are reported and skipped); returns the tasks found."""
        self._tasks.clear()
        for tdir in sorted(p for p in self.root.iterdir() if p.is_dir()):
            try:
                check_name("task", tdir.name)
            except ValueError as e:
                self._problem(tdir, f"not a task folder ({e})")
                continue
            task = self._tasks.setdefault(tdir.name, _Task())
            for f in sorted((tdir / "demos").glob("*.npz")):
                try:
                    d = trajectory.load(f)
                except TrajectoryError as e:
                    self._problem(f, str(e))
                    continue
                except Exception as e:  # noqa: BLE001 - a broken file must never stop the service
                    self._problem(f, f"unreadable ({type(e).__name__}: {e})")
                    continue
                if d.task != tdir.name or d.demo != f.stem:
                    self._problem(f, f"holds demo {d.task}/{d.demo}, expected {tdir.name}/{f.stem}")
                    continue
                task.demos[d.demo] = d
                task.hashes[d.demo] = content_hash(d)
        return self.tasks()

    def _problem(self, path: Path, msg: str) -> None:
        self.problems.append((str(path), msg))
        log.error("skipping %s: %s", path, msg)

    def tasks(self) -> list[str]:
        """Names of the tasks with at least one demo."""
        return sorted(t for t, v in self._tasks.items() if v.demos)

    def demos(self, task: str) -> list[Demo]:
        """The task's demos, ordered by demo name (the same order after every restart)."""
        t = self._tasks.get(task)
        return [t.demos[k] for k in sorted(t.demos)] if t else []

    def names(self, task: str) -> list[str]:
        t = self._tasks.get(task)
        return sorted(t.demos) if t else []

    # -- writing ---------------------------------------------------------------------------------------------
    def add(self, d: Demo) -> Added:
        """Store ``d`` durably (validated first: TrajectoryError when invalid). Same content → duplicate; a known
        demo name with new content replaces the demo (the earlier version moves to ``history/``)."""
        trajectory.validate(d, f"demo {d.task}/{d.demo}")
        sha = content_hash(d)
        t = self._tasks.setdefault(d.task, _Task())
        for name, h in t.hashes.items():
            if h == sha:
                return Added("duplicate", sha, duplicate_of=name)
        status = "replaced" if d.demo in t.demos else "new"
        if status == "replaced":    # keep the earlier version: accepted data is never lost
            old = self.demo_path(d.task, d.demo)
            keep = self.root / d.task / "history" / f"{d.demo}-{t.hashes[d.demo][:12]}.npz"
            keep.parent.mkdir(parents=True, exist_ok=True)
            if old.exists():
                os.replace(old, keep)
        atomic_write(self.demo_path(d.task, d.demo), trajectory.to_bytes(d, f"demo {d.task}/{d.demo}"))
        t.demos[d.demo] = d
        t.hashes[d.demo] = sha
        return Added(status, sha)

    def reject(self, task: str, demo: str, reason: str) -> Path | None:
        """Move a stored demo out of the task's demos into ``rejected/`` with the reason (kept on disk)."""
        t = self._tasks.get(task)
        if t is None or demo not in t.demos:
            return None
        src = self.demo_path(task, demo)
        dst = self.root / task / "rejected" / f"{demo}.npz"
        dst.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(dst.with_suffix(".txt"), (reason.rstrip() + "\n").encode())
        os.replace(src, dst)
        del t.demos[demo]
        del t.hashes[demo]
        return dst

    def demo_path(self, task: str, demo: str) -> Path:
        return self.root / check_name("task", task) / "demos" / f"{check_name('demo', demo)}.npz"

    def sha256(self, task: str, demo: str) -> str:
        t = self._tasks.get(task)
        return t.hashes.get(demo, "") if t else ""

    # -- the latest model ------------------------------------------------------------------------------------
    def save_update(self, update: TaskModelUpdate) -> None:
        atomic_write(self.root / check_name("task", update.model.task) / "model.msgpack", encode(update))

    def load_update(self, task: str) -> TaskModelUpdate | None:
        """The stored latest update of ``task`` (None if none or unreadable — reported in problems)."""
        p = self.root / check_name("task", task) / "model.msgpack"
        if not p.exists():
            return None
        try:
            return decode(p.read_bytes(), TaskModelUpdate)
        except (DecodeError, OSError) as e:
            self._problem(p, f"unreadable model ({e})")
            return None
