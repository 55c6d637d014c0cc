"""Helpers of the security tests (importable as ``sec_helpers``): service processes on the secure bus."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import helpers
from helpers import free_port

ROOT = Path(__file__).resolve().parents[2]


def tls_env(certs: Path, role: str, endpoint: str, **extra) -> dict[str, str]:
    """The environment of a process joining the secure router as ``role``."""
    return dict(os.environ, BIKVIL_TLS_DIR=str(certs), BIKVIL_TLS_ROLE=role, BIKVIL_ZENOH_MODE="client",
                BIKVIL_ZENOH_CONNECT=endpoint, BIKVIL_LOG_LEVEL="INFO", **extra)


class Proc:
    """A service process (``python -m <module>``) whose log is kept in a file for the test to read."""

    def __init__(self, module: str, env: dict, log: Path, args: tuple[str, ...] = ()):
        self.log = log
        self._f = open(log, "ab")
        self.p = subprocess.Popen([sys.executable, "-m", module, *args], env=env, stdout=self._f,
                                  stderr=subprocess.STDOUT)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(15)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self._f.close()


def wait_http(url: str, proc: Proc, timeout: float = 60.0) -> None:
    """Until ``url/healthz`` answers (helpers.wait_http), with the process's log tail in the error."""
    helpers.wait_http(url, proc.p, timeout, log=lambda: proc.text()[-3000:])


def start_ingest(procs: list, env: dict, data: Path, log: Path, **settings: str) -> tuple[Proc, str]:
    """A real ingest process on a free loopback port; (process, url)."""
    port = free_port()
    env = dict(env, BIKVIL_DATA_DIR=str(data), BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_INGEST_PORT=str(port),
               BIKVIL_INGEST_REPUBLISH_ON_START="0", BIKVIL_INSTANCE=f"ingest-{port}", **settings)
    p = Proc("bikvil_ingest", env, log)
    procs.append(p)
    url = f"http://127.0.0.1:{port}"
    wait_http(url, p)
    return p, url
