"""``python -m bikvil_ingest``: the HTTP server (uvicorn, in a thread) and the Zenoh adapter in one process."""
from __future__ import annotations

import logging
import sys
import threading

from bikvil_shared.bus import Bus
from bikvil_shared.service import run

from .settings import IngestSettings


def start(bus: Bus, settings: IngestSettings | None = None):
    """Start ingest on ``bus``; returns the stop function."""
    import uvicorn

    from .http import create_app
    from .service import IngestService

    settings = settings or IngestSettings.from_env()
    svc = IngestService(settings, bus)
    svc.start()
    config = uvicorn.Config(create_app(svc), host=settings.host, port=settings.port, log_level="warning",
                            access_log=False, lifespan="off")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="ingest-http", daemon=True)
    thread.start()
    logging.getLogger("bikvil.ingest").info("HTTP on http://%s:%d (docs at /docs), data in %s",
                                            settings.host, settings.port, settings.store_dir)

    def stop() -> None:
        server.should_exit = True
        thread.join(timeout=10)
        svc.stop()

    return stop


def main() -> int:
    try:
        settings = IngestSettings.from_env()
    except ValueError as e:
        print(f"bikvil ingest: {e}", file=sys.stderr)
        return 2
    return run("ingest", lambda bus: start(bus, settings))


if __name__ == "__main__":
    sys.exit(main())
