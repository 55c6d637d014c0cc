"""``python -m bikvil_router.health [ENDPOINT]``: exit 0 when a router answers there (container health check)."""
from __future__ import annotations

import sys

from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    endpoint = argv[0] if argv else "tcp/127.0.0.1:7447"
    try:
        bus = Bus("health", BusConfig(mode="client", connect=[endpoint]), announce=False)
    except Exception as e:
        print(f"router at {endpoint} unreachable: {e}")
        return 1
    try:
        routers = bus.alive("router")
    finally:
        bus.close()
    if not routers:
        print(f"connected to {endpoint} but no router announced itself")
        return 1
    print("ok:", ", ".join(i for _, i in routers))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
