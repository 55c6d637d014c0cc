"""Canonical references of each task's objects, kept in ``BIKVIL_DATA_DIR/tracking/canonical/<task>/<object>.npz``.

The first demo of a task that is tracked fixes an object's canonical points; writing is atomic and exclusive
(a hard link of a complete file), so when two replicas sharing the data directory race, the first wins and the
other re-matches against the winner's points.
"""
from __future__ import annotations

import io
import os
import threading
from pathlib import Path

import numpy as np

from bikvil_shared.topics import check_name

from .pipeline import CanonicalRef


class CanonicalStore:
    def __init__(self, root: Path):
        self.root = Path(root)

    def _path(self, task: str, obj: str) -> Path:
        return self.root / check_name("task", task) / f"{check_name('object', obj)}.npz"

    def load(self, task: str, objects: list[str]) -> dict[str, CanonicalRef]:
        out = {}
        for o in objects:
            p = self._path(task, o)
            if not p.is_file():
                continue
            try:
                with np.load(p, allow_pickle=False) as z:
                    desc = z["descriptors"] if z["descriptors"].size else None
                    up = z["up"].astype(np.float64) if "up" in z.files and z["up"].size == 3 else None
                    out[o] = CanonicalRef(o, str(z["category"]), z["canonical"].astype(np.float32),
                                          None if desc is None else desc.astype(np.float32), str(z["source"]), up)
            except Exception as e:
                raise ValueError(f"canonical reference {p} is unreadable ({e}); delete it to re-create") from None
        return out

    def commit(self, task: str, refs: dict[str, CanonicalRef]) -> list[str]:
        """Write each reference unless one exists; returns the objects whose reference already existed (lost race)."""
        lost = []
        for o, r in refs.items():
            p = self._path(task, o)
            p.parent.mkdir(parents=True, exist_ok=True)
            buf = io.BytesIO()
            np.savez(buf, canonical=r.canonical, category=np.array(r.category), source=np.array(r.source),
                     descriptors=r.descriptors if r.descriptors is not None else np.zeros((0, 0), np.float32),
                     up=r.up if r.up is not None else np.zeros(0))
            tmp = p.with_name(f".{p.name}.{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_bytes(buf.getvalue())
            try:
                os.link(tmp, p)  # atomic and exclusive: fails when another writer was first
            except FileExistsError:
                lost.append(o)
            finally:
                tmp.unlink(missing_ok=True)
        return lost
