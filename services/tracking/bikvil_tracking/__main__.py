"""``python -m bikvil_tracking``: the tracking service (see :mod:`bikvil_tracking.service`).

Settings come from ``BIKVIL_TRACKING_<FIELD>`` variables (see :mod:`bikvil_tracking.settings`).
"""
from __future__ import annotations

import sys

from bikvil_shared import service

from .service import TrackingService
from .settings import TrackingSettings


def main() -> int:
    try:
        settings = TrackingSettings.from_env()
    except ValueError as e:
        print(f"bikvil tracking: bad setting: {e}", file=sys.stderr)
        return 2

    def start(bus):
        return TrackingService(bus, settings).start().stop

    return service.run("tracking", start)


if __name__ == "__main__":
    raise SystemExit(main())
