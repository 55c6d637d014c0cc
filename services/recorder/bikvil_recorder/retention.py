"""Retention of recordings: keep the folder under a total size and age, deleting the oldest files first.

Which files go (pure :func:`to_delete`): with files sorted by their last write time t (oldest first),

1. every file with ``now − t > keep_age_s`` (when ``keep_age_s > 0``);
2. then, oldest first, files until Σ size ≤ ``keep_bytes`` (when ``keep_bytes > 0``), the size of the file being
   written counted in Σ but that file itself never deleted.

:func:`enforce` applies it to a folder: only this recorder's files (``<prefix>-*.mcap`` and stale
``<prefix>-*.mcap.active`` left by a killed recorder) are considered, never other files a user put there.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("bikvil.recorder.retention")

DAY_S = 86400.0


@dataclass
class RetentionSettings:
    """How much recording a folder keeps (0 = no limit)."""

    #: most bytes of recordings kept together (the file being written included); 4 GiB ≈ 300 h of the idle stack's
    #: 13 MB/h (the 50 Hz controller state)
    keep_bytes: int = 4 * 1024**3
    #: files last written longer ago than this (s) are deleted; a week
    keep_age_s: float = 7 * DAY_S
    #: least seconds between two checks while recording (a check also follows every completed file)
    check_s: float = 60.0


@dataclass(frozen=True)
class FileInfo:
    path: Path
    size: int       #: bytes
    mtime: float    #: last write, s since the epoch


def to_delete(files: list[FileInfo], active_size: int, now: float, s: RetentionSettings) -> list[Path]:
    """The files to delete (oldest first) so the rest is within ``s``; ``active_size``: the file being written."""
    doomed: list[Path] = []
    total = active_size + sum(f.size for f in files)
    for f in sorted(files, key=lambda f: (f.mtime, f.path.name)):
        too_old = s.keep_age_s > 0 and now - f.mtime > s.keep_age_s
        too_big = s.keep_bytes > 0 and total > s.keep_bytes
        if not (too_old or too_big):
            continue
        doomed.append(f.path)
        total -= f.size
    return doomed


def recorder_files(directory: Path, prefix: str, exclude: Path | None = None) -> list[FileInfo]:
    """This recorder's files in ``directory`` (complete and stale ``.active`` ones) but ``exclude``."""
    out = []
    for p in list(directory.glob(f"{prefix}-*.mcap")) + list(directory.glob(f"{prefix}-*.mcap.active")):
        if exclude is not None and p == exclude:
            continue
        try:
            st = p.stat()
        except OSError:       # deleted meanwhile
            continue
        out.append(FileInfo(p, st.st_size, st.st_mtime))
    return out


def enforce(directory: str | Path, prefix: str, active: Path | None, s: RetentionSettings,
            now: float | None = None) -> list[Path]:
    """Delete what :func:`to_delete` names among this recorder's files; returns the deleted paths."""
    d = Path(directory)
    try:
        active_size = active.stat().st_size if active is not None else 0
    except OSError:
        active_size = 0
    deleted = []
    for p in to_delete(recorder_files(d, prefix, active), active_size, time.time() if now is None else now, s):
        try:
            p.unlink()
        except FileNotFoundError:
            continue
        except OSError as e:
            log.error("retention: cannot delete %s: %s", p, e)
            continue
        deleted.append(p)
    if deleted:
        log.info("retention (keep %.0f MB, %.1f days): deleted %s", s.keep_bytes / 1e6, s.keep_age_s / DAY_S,
                 ", ".join(p.name for p in deleted))
    return deleted
