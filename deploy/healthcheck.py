"""Container health check: healthy when this container's own liveliness token is seen on the bus.

    python /opt/bikvil/healthcheck.py [SERVICE]      exit 0 healthy, 1 not

The router is checked by ``bikvil_router.health`` on ``$BIKVIL_ROUTER_HEALTH`` (``tcp/127.0.0.1:7447``).
Any other service is ``SERVICE`` or ``$BIKVIL_SERVICE``; the instance is ``$BIKVIL_INSTANCE`` or
``<service>-<hostname>`` (what ``deploy/entrypoint.sh`` gives the service). The check joins the bus
as a Zenoh client of the same router the service uses (``BIKVIL_ZENOH_CONNECT``), without announcing
itself, and looks for ``bikvil/alive/<service>/<instance>``. A service that is up but has lost its
router, or has not declared its token yet, is reported unhealthy.
"""
from __future__ import annotations

import os
import socket
import sys
from dataclasses import dataclass


@dataclass
class HealthSettings:
    """How long the check waits."""

    #: seconds to wait for liveliness replies (well under the compose healthcheck timeout)
    reply_timeout_s: float = 3.0


def own_instance(service: str, env: dict[str, str] | None = None) -> str:
    e = os.environ if env is None else env
    return e.get("BIKVIL_INSTANCE") or f"{service}-{socket.gethostname()}"


def check(service: str, env: dict[str, str] | None = None, settings: HealthSettings | None = None) -> tuple[bool, str]:
    """(healthy, message) for ``service`` whose instance runs in this container."""
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    s = settings or HealthSettings()
    e = dict(os.environ if env is None else env)
    instance = own_instance(service, e)
    mode = "client" if e.get("BIKVIL_ZENOH_MODE", "client") != "peer" else "peer"
    try:
        bus = Bus("health", BusConfig.from_env(e, mode=mode), announce=False)
    except Exception as err:  # router unreachable, bad endpoint
        return False, f"cannot join the bus at {e.get('BIKVIL_ZENOH_CONNECT', '(default)')}: {err}"
    try:
        seen = bus.alive(service, timeout=s.reply_timeout_s)
    finally:
        bus.close()
    if (service, instance) in seen:
        return True, f"ok: {service}/{instance} alive"
    others = ", ".join(i for _, i in seen) or "none"
    return False, f"no liveliness token bikvil/alive/{service}/{instance} (instances seen: {others})"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    service = argv[0] if argv else os.environ.get("BIKVIL_SERVICE", "")
    if not service:
        print("healthcheck: name the service (argument or BIKVIL_SERVICE)")
        return 1
    if service == "router":           # the router is healthy when it answers on its own port
        from bikvil_router.health import main as router_health

        return router_health([os.environ.get("BIKVIL_ROUTER_HEALTH", "tcp/127.0.0.1:7447")])
    ok, msg = check(service)
    print(msg)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
