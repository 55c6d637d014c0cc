"""Replay recorded messages onto the bus at the recorded rate (× ``speed``) or as fast as possible."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Iterable

from .mcapio import Record, read, recordings


def schedule(records: Iterable[Record], speed: float) -> Iterable[tuple[float, Record]]:
    """(delay from start in s, record): recorded spacing divided by ``speed``; ``speed <= 0`` → no delays."""
    t0 = None
    for r in records:
        if t0 is None:
            t0 = r.log_time
        yield ((r.log_time - t0) / 1e9 / speed if speed > 0 else 0.0), r


def replay(path: str | Path, put: Callable[[str, bytes], None], speed: float = 1.0,
           on_message: Callable[[int], None] | None = None) -> int:
    """Publish every message of ``path`` (a file or a directory of recordings) through ``put(key, data)``."""
    n = 0
    for f in recordings(path):
        start = time.monotonic()
        for delay, rec in schedule(read(f), speed):
            wait = start + delay - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            put(rec.key, rec.data)
            n += 1
            if on_message:
                on_message(n)
    return n
