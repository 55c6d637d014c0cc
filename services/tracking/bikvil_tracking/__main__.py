"""``python -m bikvil_tracking``: the tracking service (see :mod:`bikvil_tracking.service`)."""
from __future__ import annotations

from bikvil_shared import service

from .service import start


def main() -> int:
    return service.run("tracking", start)


if __name__ == "__main__":
    raise SystemExit(main())
