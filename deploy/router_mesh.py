"""Start a router that meshes with every other router behind a headless Service (Kubernetes DaemonSet).

    python /opt/bikvil/router_mesh.py [--mesh NAME] [--port 7447]

Resolves ``NAME`` (default ``$BIKVIL_ROUTER_MESH``), a headless Service with ``publishNotReadyAddresses``,
to the IPs of all router pods, drops this pod's own IP (``$POD_IP``) and runs ``python -m bikvil_router``
connected to the rest. A router that starts later connects to all routers already running, so the mesh
stays complete as nodes join; Zenoh's link-state routing forwards across it. With no other router yet
(the first node, or DNS not ready) the router starts alone and the others connect to it.
"""
from __future__ import annotations

import argparse
import os
import socket
import sys


def peer_endpoints(name: str, port: int, own_ip: str | None) -> list[str]:
    """``tcp/<ip>:<port>`` of every address ``name`` resolves to, except ``own_ip``; [] when unresolvable."""
    if not name:
        return []
    try:
        infos = socket.getaddrinfo(name, port, type=socket.SOCK_STREAM)
    except socket.gaierror:
        return []
    ips = sorted({i[4][0] for i in infos} - {own_ip})
    return [f"tcp/[{ip}]:{port}" if ":" in ip else f"tcp/{ip}:{port}" for ip in ips]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="router_mesh", description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=os.environ.get("BIKVIL_ROUTER_MESH", ""), help="headless Service name")
    ap.add_argument("--port", type=int, default=7447)
    a = ap.parse_args(argv)
    peers = peer_endpoints(a.mesh, a.port, os.environ.get("POD_IP"))
    print(f"router_mesh: listening on {a.port}, meshing with {peers or 'nobody yet'}", flush=True)
    cmd = [sys.executable, "-m", "bikvil_router", "--listen", f"tcp/0.0.0.0:{a.port}", "--connect", ",".join(peers)]
    os.execv(sys.executable, cmd)
    return 0  # not reached


if __name__ == "__main__":
    raise SystemExit(main())
