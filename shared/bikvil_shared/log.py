"""Logging set-up shared by all services: one line per record, service name first."""
from __future__ import annotations

import logging
import os
import sys


def setup(service: str, level: str | None = None) -> logging.Logger:
    level = (level or os.environ.get("BIKVIL_LOG_LEVEL", "INFO")).upper()
    root = logging.getLogger()
    if not any(getattr(h, "_bikvil", False) for h in root.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter(f"%(asctime)s {service} %(levelname)s %(name)s: %(message)s"))
        h._bikvil = True  # type: ignore[attr-defined]
        root.addHandler(h)
    root.setLevel(level)
    return logging.getLogger(f"bikvil.{service}")
