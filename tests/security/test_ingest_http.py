"""Ingest's HTTP API on a real uvicorn server: tokens on every endpoint but /healthz, only Bearer, the upload
limit enforced while the body streams in (measured server-side), the cap on concurrent uploads, no server path
in any error."""
from __future__ import annotations

import socket
import threading

import httpx
import numpy as np
import pytest
import uvicorn
from helpers import free_port, wait_for

from bikvil_ingest.http import create_app
from bikvil_ingest.service import IngestService
from bikvil_ingest.settings import IngestSettings
from bikvil_shared import trajectory

TOKEN, READ = "full-token-for-tests", "read-only-token"
LIMIT = 2 << 20


class Counting:
    """ASGI wrapper counting the request-body bytes the app takes from the server (what is read of the client)."""

    def __init__(self, app):
        self.app, self.read, self.largest = app, 0, 0

    async def __call__(self, scope, receive, send):
        async def counted():
            msg = await receive()
            if msg["type"] == "http.request":
                n = len(msg.get("body", b""))
                self.read += n
                self.largest = max(self.largest, n)
            return msg
        await self.app(scope, counted, send)


@pytest.fixture
def server(tmp_path):
    """A real ingest HTTP server (no bus) on a free port; yields (url, counter, app)."""
    s = IngestSettings.from_env({"BIKVIL_DATA_DIR": str(tmp_path)}, host="127.0.0.1", port=free_port(),
                                token=TOKEN, read_token=READ, max_upload_bytes=LIMIT, max_concurrent_uploads=1)
    svc = IngestService(s, None)
    app = create_app(svc)
    counter = Counting(app)
    srv = uvicorn.Server(uvicorn.Config(counter, host=s.host, port=s.port, log_level="warning", lifespan="off"))
    t = threading.Thread(target=srv.run, daemon=True)
    t.start()
    assert wait_for(lambda: srv.started, 20)
    yield f"http://{s.host}:{s.port}", counter, app, svc
    srv.should_exit = True
    t.join(10)


def _traj(seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    return trajectory.to_bytes(trajectory.Demo(
        task="pour", demo="t", time=np.arange(5) / 10.0, points={"cup": rng.normal(0, 0.1, (5, 6, 3)).astype(np.float32)},
        hands={}, categories={"cup": "cup"}))


def test_every_endpoint_but_healthz_needs_a_bearer_token(server):
    url, _, app, _ = server
    gets = sorted({r.path for r in app.routes if "GET" in getattr(r, "methods", ())
                   and "{" not in r.path and r.path != "/healthz"})
    assert {"/docs", "/openapi.json", "/v1/tasks"} <= set(gets)
    gets += ["/v1/demos/abc", "/v1/tasks/pour/model"]
    for path in gets:
        for headers in ({}, {"Authorization": TOKEN}, {"Authorization": f"Basic {TOKEN}"},
                        {"Authorization": "Bearer wrong"}):
            r = httpx.get(url + path, headers=headers)
            assert r.status_code == 401, (path, headers, r.status_code)
            assert r.headers.get("www-authenticate") == "Bearer"
        r = httpx.get(url + path, headers={"Authorization": f"Bearer {READ}"})
        assert r.status_code != 401, (path, r.text)
    assert httpx.get(url + "/healthz").status_code == 200
    assert httpx.get(url + "/openapi.json", headers={"Authorization": f"Bearer {TOKEN}"}).json()["security"]
    # the read token cannot upload; the full one can
    files = {"file": ("t.npz", _traj())}
    r = httpx.post(url + "/v1/demos", data={"task": "pour"}, files=files, headers={"Authorization": f"Bearer {READ}"})
    assert r.status_code == 403 and "upload" in r.json()["message"]
    r = httpx.post(url + "/v1/demos", data={"task": "pour"}, files=files, headers={"Authorization": TOKEN})
    assert r.status_code == 401
    r = httpx.post(url + "/v1/demos", data={"task": "pour"}, files=files,
                   headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 201, r.text


def _chunked_upload(url: str, total: int, piece: int = 256 << 10) -> tuple[int, int]:
    """POST a multipart body of ``total`` file bytes with chunked transfer encoding on a raw socket, sending
    until the server answers or closes. (HTTP status, bytes sent)."""
    host, port = url.removeprefix("http://").split(":")
    b = "XbikvilBoundary"
    head = (f"--{b}\r\nContent-Disposition: form-data; name=\"task\"\r\n\r\npour\r\n--{b}\r\nContent-Disposition: "
            f"form-data; name=\"file\"; filename=\"big.npz\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode()
    s = socket.create_connection((host, int(port)))
    s.sendall((f"POST /v1/demos HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nTransfer-Encoding: chunked\r\n"
               f"Content-Type: multipart/form-data; boundary={b}\r\n\r\n").encode())
    sent, block = 0, b"PK" + bytes(piece - 2)
    s.settimeout(0.05)
    answer = b""
    try:
        for data in [head] + [block] * (total // piece):
            s.sendall(f"{len(data):x}\r\n".encode() + data + b"\r\n")
            sent += len(data)
            try:
                answer += s.recv(65536)
            except socket.timeout:
                continue
            if answer:
                break
        s.settimeout(10)
        while b"\r\n" not in answer:
            answer += s.recv(65536)
    except (BrokenPipeError, ConnectionResetError):
        s.settimeout(10)
        try:
            answer += s.recv(65536)
        except OSError:
            pass
    finally:
        s.close()
    return int(answer.split(b" ")[1]), sent


def test_over_limit_chunked_upload_stops_at_the_limit(server):
    url, counter, _, svc = server
    status, sent = _chunked_upload(url, 60 << 20)
    assert status == 413
    extra = svc.settings.max_form_extra_bytes
    # the app took at most the limit (+ form framing) plus one network read from the client, never the 60 MB
    assert counter.read <= LIMIT + extra + counter.largest, (counter.read, counter.largest)
    assert counter.read < 4 * LIMIT and sent < 60 << 20
    print(f"\n  60 MB chunked against {LIMIT} B: app read {counter.read} B (largest read {counter.largest} B), "
          f"client sent {sent} B before the 413")
    # a declared Content-Length over the limit is refused before any of the body is read
    counter.read = 0
    r = httpx.post(url + "/v1/demos", content=b"x" * (LIMIT + extra + 1), headers={
        "Authorization": f"Bearer {TOKEN}", "Content-Type": "multipart/form-data; boundary=x"})
    assert r.status_code == 413 and counter.read <= counter.largest
    assert not list((svc.settings.store_dir / "blobs").iterdir())


def test_concurrent_upload_cap(server):
    url, _, app, _ = server
    host, port = url.removeprefix("http://").split(":")
    slow = socket.create_connection((host, int(port)))   # an upload that sends its headers and stalls
    slow.sendall((f"POST /v1/demos HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Length: 1000\r\n"
                  "Content-Type: multipart/form-data; boundary=zz\r\n\r\n--zz\r\n").encode())
    try:
        assert wait_for(lambda: app.state.upload_slots.busy == 1, 10)
        r = httpx.post(url + "/v1/demos", data={"task": "pour"}, files={"file": ("t.npz", _traj(1))},
                       headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 429 and r.headers["retry-after"] == "1"
    finally:
        slow.close()
    assert wait_for(lambda: app.state.upload_slots.busy == 0, 10)
    r = httpx.post(url + "/v1/demos", data={"task": "pour"}, files={"file": ("t.npz", _traj(1))},
                   headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 201, r.text


def test_internal_errors_name_no_server_path(server, monkeypatch, tmp_path):
    url, _, _, svc = server

    def broken():
        raise OSError(5, "Input/output error", str(tmp_path / "ingest" / "index.json"))
    monkeypatch.setattr(svc, "tasks_json", broken)
    r = httpx.get(url + "/v1/tasks", headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 500 and "OSError" in r.json()["message"]
    assert str(tmp_path) not in r.text and "/ingest" not in r.text


def test_truncated_and_malformed_bodies(server):
    url, _, _, _ = server
    h = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "multipart/form-data; boundary=zz"}
    r = httpx.post(url + "/v1/demos", content=b"--zz\r\nContent-Disposition: form-data; name=\"task\"\r\n\r\npo",
                   headers=h)
    assert r.status_code == 400 and "truncated" in r.json()["message"]
    r = httpx.post(url + "/v1/demos", content=b"--zz\r\nContent-Disposition: form-data; name=\"task\"\r\n\r\n"
                   + b"t" * 5000 + b"\r\n--zz--\r\n", headers=h)
    assert r.status_code == 413 and "'task'" in r.json()["message"]
    two = b"".join(b"--zz\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a%d\"\r\n\r\nx\r\n" % i
                   for i in range(2)) + b"--zz--\r\n"
    r = httpx.post(url + "/v1/demos", content=two, headers=h)
    assert r.status_code == 400 and "more than one file" in r.json()["message"]
