"""``bikvil up --secure``: the local stack with a TLS router on loopback, the services as clients with their
role's certificate, and ingest's token required."""
from __future__ import annotations

import os

import httpx
import pytest
import zenoh
from helpers import free_port, wait_for

from bikvil_cli.local import LocalStack
from bikvil_shared import pki


def test_local_stack_secure(tmp_path):
    certs, data = tmp_path / "certs", tmp_path / "data"
    pki.write(certs)
    port, http = free_port(), free_port()
    env = dict(os.environ, BIKVIL_DATA_DIR=str(data), BIKVIL_INGEST_HOST="127.0.0.1",
               BIKVIL_INGEST_PORT=str(http), BIKVIL_LOG_LEVEL="INFO")
    stack = LocalStack(port, ["ingest"], log_dir=tmp_path / "logs", env=env, certs=certs).start()
    try:
        assert stack.endpoint == f"tls/127.0.0.1:{port}"
        from bikvil_shared.bus import Bus
        from bikvil_shared.config import BusConfig
        os.environ.update(BIKVIL_TLS_DIR=str(certs), BIKVIL_TLS_ROLE="viewer")
        try:
            viewer = Bus("cli", BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]), announce=False)
        finally:
            del os.environ["BIKVIL_TLS_DIR"], os.environ["BIKVIL_TLS_ROLE"]
        try:
            assert wait_for(lambda: ("ingest", "ingest-local") in viewer.alive(timeout=1), 60), \
                (tmp_path / "logs" / "ingest.log").read_text()[-2000:]
        finally:
            viewer.close()
        with pytest.raises(zenoh.ZError):   # the plain embedded way in is closed
            Bus("cli", BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]), announce=False)
        url = f"http://127.0.0.1:{http}"
        def up():
            try:
                return httpx.get(f"{url}/healthz").status_code == 200
            except httpx.HTTPError:
                return False
        assert wait_for(up, 60)
        token = (data / "ingest" / "token").read_text().strip()
        assert (data / "ingest" / "token").stat().st_mode & 0o077 == 0 and len(token) >= 43   # 256 bits, private
        assert httpx.get(f"{url}/v1/tasks").status_code == 401
        assert httpx.get(f"{url}/v1/tasks", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert token in (tmp_path / "logs" / "ingest.log").read_text()      # printed once in the log
    finally:
        stack.stop()
