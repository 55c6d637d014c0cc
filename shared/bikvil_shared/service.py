"""Run a service adapter until SIGINT/SIGTERM: log set-up, bus, liveliness, clean shutdown."""
from __future__ import annotations

import signal
import threading
from typing import Callable

from .bus import Bus
from .config import BusConfig
from .log import setup


def run(service: str, start: Callable[[Bus], Callable[[], None] | None], config: BusConfig | None = None) -> int:
    """Open the bus as ``service``, call ``start(bus)`` (which declares its entities and may return a
    stop function), then wait for SIGINT/SIGTERM and close everything. Returns the exit code."""
    log = setup(service)
    stop_evt = threading.Event()

    def on_signal(signum, frame):
        stop_evt.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    bus = Bus(service, config, announce=False)
    stopper = None
    try:
        bus.metrics.serve(bus)   # bikvil/status/<service>/<instance>: counts and stage latencies
        stopper = start(bus)
        bus.announce()   # alive only once start(bus) declared every subscriber and queryable
        log.info("%s up as %s", service, bus.instance)
        while not stop_evt.wait(0.5):
            pass
    finally:
        if stopper:
            try:
                stopper()
            except Exception:
                log.exception("stop failed")
        bus.close()
        log.info("%s stopped", service)
    return 0
