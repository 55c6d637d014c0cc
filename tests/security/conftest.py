"""Fixtures of the security tests: certificates (ours and another CA's), a real router with TLS and the access
rules of deploy/zenoh/access.json5, buses joined to it under a role, and service processes on it."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers import free_port, wait_port  # noqa: E402
from sec_helpers import Proc  # noqa: E402


@pytest.fixture(scope="session")
def certs(tmp_path_factory) -> Path:
    """A folder written by ``bikvil certs`` (every role, ca.crt)."""
    from bikvil_shared import pki
    out = tmp_path_factory.mktemp("certs")
    pki.write(out, pki.ROLES + ("operator-alice",))
    return out


@pytest.fixture(scope="session")
def foreign_certs(tmp_path_factory) -> Path:
    """The same roles signed by another CA."""
    from bikvil_shared import pki
    out = tmp_path_factory.mktemp("foreign")
    pki.write(out)
    return out


@pytest.fixture(scope="module")
def secure_router(certs, tmp_path_factory):
    """``tls/localhost:<port>`` of a router process with mTLS and the access rules of deploy/zenoh/ (generated
    for the operators ``operator`` and ``operator-alice``)."""
    from bikvil_shared import access
    rules = tmp_path_factory.mktemp("rules") / "access.json5"
    rules.write_text(access.render(("operator", "operator-alice")))
    port = free_port()
    env = dict(os.environ, BIKVIL_TLS_DIR=str(certs), BIKVIL_TLS_ROLE="router", BIKVIL_TLS_ACCESS=str(rules),
               BIKVIL_LOG_LEVEL="WARNING", BIKVIL_INSTANCE=f"router-{port}")
    p = subprocess.Popen([sys.executable, "-m", "bikvil_router", "--listen", f"tls/127.0.0.1:{port}"], env=env)
    wait_port(port)
    yield f"tls/localhost:{port}"
    p.terminate()
    p.wait(10)


class RoleBus:
    """``open(role)`` → a Bus joined to the secure router with ``<role>.crt``; all closed at the end."""

    def __init__(self, endpoint: str, certs: Path):
        self.endpoint, self.certs, self.made = endpoint, certs, []

    def open(self, role: str, certs: Path | None = None, service: str | None = None, tls: bool = True):
        from bikvil_shared.bus import Bus
        from bikvil_shared.config import BusConfig
        saved = {k: os.environ.pop(k, None) for k in ("BIKVIL_TLS_DIR", "BIKVIL_TLS_ROLE", "BIKVIL_SERVICE")}
        try:
            if tls:
                os.environ["BIKVIL_TLS_DIR"] = str(certs or self.certs)
                os.environ["BIKVIL_TLS_ROLE"] = role
            b = Bus(service or role, BusConfig(mode="client", connect=[self.endpoint]), announce=service is not None)
        finally:
            for k, v in saved.items():
                os.environ.pop(k, None)
                if v is not None:
                    os.environ[k] = v
        self.made.append(b)
        return b

    def close(self):
        for b in self.made:
            b.close()


@pytest.fixture
def role_bus(secure_router, certs):
    rb = RoleBus(secure_router, certs)
    yield rb
    rb.close()


@pytest.fixture
def procs():
    made: list[Proc] = []
    yield made
    for p in made:
        p.stop()


