"""``python -m bikvil_recorder [--out DIR] [--key KEY]``: record the bus to MCAP until stopped.

Settings (``settings.py``): BIKVIL_RECORD_DIR ($BIKVIL_DATA_DIR/recordings), BIKVIL_RECORD_MAX_MB (512),
BIKVIL_RECORD_MAX_AGE_S (3600), BIKVIL_RECORD_FLUSH_S (2), BIKVIL_RECORD_KEEP_MB (4096), BIKVIL_RECORD_KEEP_AGE_S
(604800). Options override them.
"""
from __future__ import annotations

import argparse
import sys

from bikvil_shared import service

from .recorder import Recorder
from .settings import MIB, RecorderSettings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bikvil-recorder")
    ap.add_argument("--out", help="output folder (BIKVIL_RECORD_DIR)")
    ap.add_argument("--key", help="key expression to record")
    ap.add_argument("--max-mb", type=float, help="start a new file beyond this size (BIKVIL_RECORD_MAX_MB)")
    ap.add_argument("--max-age", type=float, help="start a new file after this many s (BIKVIL_RECORD_MAX_AGE_S)")
    ap.add_argument("--flush-s", type=float, help="readers of the active file lag at most this (BIKVIL_RECORD_FLUSH_S)")
    ap.add_argument("--keep-mb", type=float, help="keep at most this many MiB of files (BIKVIL_RECORD_KEEP_MB, 0 = all)")
    ap.add_argument("--keep-age", type=float, help="delete files older than this many s (BIKVIL_RECORD_KEEP_AGE_S)")
    a = ap.parse_args(argv)
    over = {"dir": a.out, "key": a.key, "rotation.max_age_s": a.max_age, "rotation.flush_s": a.flush_s,
            "retention.keep_age_s": a.keep_age,
            "rotation.max_bytes": None if a.max_mb is None else int(a.max_mb * MIB),
            "retention.keep_bytes": None if a.keep_mb is None else int(a.keep_mb * MIB)}
    try:
        s = RecorderSettings.from_env(**{k: v for k, v in over.items() if v is not None})
    except ValueError as e:
        print(f"bikvil-recorder: {e}", file=sys.stderr)
        return 2

    def start(bus):
        rec = Recorder(bus, s.out, s.key, s.rotation, retention=s.retention)
        return rec.close

    return service.run("recorder", start)


if __name__ == "__main__":
    raise SystemExit(main())
