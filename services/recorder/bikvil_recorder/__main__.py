"""``python -m bikvil_recorder [--out DIR] [--key KEY]``: record the bus to MCAP until stopped.

Settings: BIKVIL_RECORD_DIR (default $BIKVIL_DATA_DIR/recordings), BIKVIL_RECORD_MAX_MB (512),
BIKVIL_RECORD_MAX_AGE_S (3600).
"""
from __future__ import annotations

import argparse
import os

from bikvil_shared import service, topics
from bikvil_shared.config import data_dir

from .mcapio import RotationSettings
from .recorder import Recorder


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bikvil-recorder")
    ap.add_argument("--out", default=os.environ.get("BIKVIL_RECORD_DIR") or str(data_dir() / "recordings"))
    ap.add_argument("--key", default=topics.EVERYTHING)
    ap.add_argument("--max-mb", type=float, default=float(os.environ.get("BIKVIL_RECORD_MAX_MB", 512)))
    ap.add_argument("--max-age", type=float, default=float(os.environ.get("BIKVIL_RECORD_MAX_AGE_S", 3600)))
    a = ap.parse_args(argv)
    settings = RotationSettings(max_bytes=int(a.max_mb * 1024 * 1024), max_age_s=a.max_age)

    def start(bus):
        rec = Recorder(bus, a.out, a.key, settings)
        return rec.close

    return service.run("recorder", start)


if __name__ == "__main__":
    raise SystemExit(main())
