"""The benchmarks' one wait on a condition (bench scripts run as ``python bench/<script>.py``, so it imports as
``waiting``)."""
from __future__ import annotations

import time


def wait_for(cond, timeout: float, what: str, interval: float = 0.01) -> None:
    """Poll ``cond()`` every ``interval`` s until truthy; RuntimeError naming ``what`` after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(interval)
