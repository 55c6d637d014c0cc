"""The recorder adapter: every sample under ``bikvil/**`` into rotating MCAP files, readable while written
(see :mod:`.mcapio`), old files deleted by the retention policy (:mod:`.retention`)."""
from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

import zenoh

from bikvil_shared import topics
from bikvil_shared.bus import Bus

from .mcapio import Record, RotatingWriter, RotationSettings, message_type
from .retention import RetentionSettings

log = logging.getLogger("bikvil.recorder")


def sample_time_ns(sample: zenoh.Sample) -> int:
    """The publisher's timestamp (NTP64 → ns since the epoch), or now when the sample has none."""
    ts = sample.timestamp
    if ts is None:
        return time.time_ns()
    try:
        return int(ts.get_time().timestamp() * 1e9)
    except Exception:
        return time.time_ns()


class Recorder:
    """Subscribes to ``key`` and writes each sample (on a writer thread, so the bus is never blocked)."""

    def __init__(self, bus: Bus, directory: str | Path, key: str = topics.EVERYTHING,
                 settings: RotationSettings | None = None, prefix: str = "bikvil",
                 retention: RetentionSettings | None = None):
        self.writer = RotatingWriter(directory, prefix, settings, retention)
        self.count = 0
        self._q: queue.Queue[Record | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()
        self._sub = bus.subscribe_raw(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        self._q.put(Record(key=str(sample.key_expr), type=message_type(data), data=data,
                           log_time=time.time_ns(), publish_time=sample_time_ns(sample)))

    def _run(self) -> None:
        wait = max(0.05, min(1.0, self.writer.settings.flush_s))   # idle: flush, rotate and retain on time
        while True:
            try:
                rec = self._q.get(timeout=wait)
            except queue.Empty:
                try:
                    self.writer.tick()
                except Exception:
                    log.exception("recorder housekeeping failed")
                continue
            if rec is None:
                return
            try:
                self.writer.write(rec)
                self.count += 1
            except Exception:
                log.exception("could not write a message on %s", rec.key)

    def close(self) -> Path:
        """Stop recording: undeclare the subscription (nothing more is queued), write what is queued, close the
        file; the path of the last file."""
        try:
            self._sub.undeclare()
        except Exception:                     # the session may already be closed
            log.debug("recorder subscription already gone", exc_info=True)
        self._q.put(None)
        self._thread.join(30)
        path = self.writer.close()
        log.info("recorded %d messages; last file %s", self.count, path)
        return path
