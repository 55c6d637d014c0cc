"""The web console of bikvil, served by ingest at ``/`` (see docs/console.md).

:func:`include` adds its routes (:mod:`.routes`) to the ingest app and starts its bus side (:mod:`.hub`).
The live Foxglove bridge is its own process: ``python -m bikvil_ingest.console.foxglove_live``.
"""
from __future__ import annotations

from fastapi import FastAPI

from .hub import Hub
from .settings import ConsoleSettings


def include(app: FastAPI, svc, settings: ConsoleSettings | None = None) -> Hub | None:
    """Serve the console on ``app`` for the ingest service ``svc`` (its bus and store); None when disabled."""
    s = settings or ConsoleSettings.from_env()
    if not s.enabled:
        return None
    from .routes import console_router

    hub = Hub(svc.bus, s, svc.settings.store_dir)
    hub.views.models.update(svc.models)     # the models ingest has kept (constraints in the 3-D view)
    hub.start()
    app.include_router(console_router(hub))
    app.state.console = hub
    return hub
