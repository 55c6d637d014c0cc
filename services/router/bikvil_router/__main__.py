"""``python -m bikvil_router``: a Zenoh router (zenohd is not installable here).

Listens on ``BIKVIL_ZENOH_LISTEN`` (default ``tcp/0.0.0.0:7447``); meshes with the routers
listed in ``BIKVIL_ZENOH_CONNECT`` (default none). Announces ``bikvil/alive/router/<instance>``.
"""
from __future__ import annotations

import argparse
import os

from bikvil_shared import service
from bikvil_shared.config import BusConfig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bikvil-router", description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default=os.environ.get("BIKVIL_ZENOH_LISTEN", "tcp/0.0.0.0:7447"),
                    help="comma-separated endpoints to listen on")
    ap.add_argument("--connect", default=os.environ.get("BIKVIL_ROUTER_PEERS", ""),
                    help="comma-separated endpoints of other routers to mesh with")
    a = ap.parse_args(argv)
    cfg = BusConfig(mode="router", listen=[e for e in a.listen.split(",") if e],
                    connect=[e for e in a.connect.split(",") if e])
    return service.run("router", lambda bus: None, cfg)


if __name__ == "__main__":
    raise SystemExit(main())
