"""Bearer-token authentication of the ingest HTTP API (and of any APIRouter mounted on it).

Scopes:

- ``read``    — GET endpoints (demos, tasks, models, the OpenAPI docs);
- ``upload``  — POST a demo, re-publish one;
- ``operate`` — endpoints that act on the system (console, scene routes).

Tokens come from the ingest settings: ``token`` grants every scope, ``read_token`` (optional) grants ``read``.
Only ``Authorization: Bearer <token>`` is accepted (a bare token or another scheme is a 401). Tokens are
compared in constant time (:func:`hmac.compare_digest`).

When no token is configured, :func:`ensure_token` generates one (``secrets.token_urlsafe(32)``, 256 bits),
stores it in ``<data>/ingest/token`` (mode 0600) and logs it once; later starts read it back. Ingest runs open
only on a loopback ``host``: with ``auth="off"``, or ``auth="auto"`` (the default) and no token set (the
embedded default of ``bikvil up``); on any other address a token is always required.

Use in a router::

    from bikvil_ingest.auth import require
    router = APIRouter(dependencies=[Depends(require("read"))])
    @router.post("/v1/scene", dependencies=[Depends(require("operate"))]) ...
"""
from __future__ import annotations

import hmac
import logging
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request

from .errors import IngestError

log = logging.getLogger("bikvil.ingest.auth")

SCOPES = ("read", "upload", "operate")
LOOPBACK = ("127.0.0.1", "::1", "localhost")
TOKEN_FILE = "token"


@dataclass
class Auth:
    """Which token grants which scopes. ``open=True``: no authentication (loopback only)."""

    grants: dict[str, frozenset[str]] = field(default_factory=dict)
    open: bool = False

    def scopes_of(self, token: str | None) -> frozenset[str] | None:
        """The scopes ``token`` grants (None when it matches no configured token); constant-time compare."""
        if not token:
            return None
        found = None
        for known, scopes in self.grants.items():
            if hmac.compare_digest(token.encode(), known.encode()):
                found = scopes
        return found

    def check(self, authorization: str | None, scope: str) -> None:
        """Raise a 401/403 :class:`IngestError` unless the ``Authorization`` header grants ``scope``."""
        if scope not in SCOPES:
            raise ValueError(f"unknown scope {scope!r} (one of {', '.join(SCOPES)})")
        if self.open:
            return
        token = bearer(authorization)
        scopes = self.scopes_of(token)
        if scopes is None:
            raise IngestError(401, "unauthorized", "the token is wrong" if token else
                              "this server needs a token: send 'Authorization: Bearer <token>'", "Authorization")
        if scope not in scopes:
            raise IngestError(403, "forbidden", f"this token does not grant the {scope!r} scope", "Authorization")

    def check_token(self, token: str | None, scope: str) -> None:
        """Like :meth:`check` for a bare token carried in a message (``DemoUpload.token``)."""
        self.check(f"Bearer {token}" if token else None, scope)


def bearer(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header; None for a missing header or another scheme."""
    if not authorization:
        return None
    scheme, _, value = authorization.strip().partition(" ")
    value = value.strip()
    if scheme.lower() != "bearer" or not value or " " in value:
        return None
    return value


def is_loopback(host: str) -> bool:
    return host in LOOPBACK or host.startswith("127.")


def ensure_token(settings) -> Auth:
    """The :class:`Auth` of ``settings`` (an IngestSettings); generates and stores a token when none is set.

    ``settings.auth``: ``token`` always needs one; ``auto`` runs open on a loopback ``host`` when no token is
    set; ``off`` runs open and is refused (ValueError) unless ``host`` is loopback, so ingest never listens
    open on a network.
    """
    if settings.auth == "off":
        if not is_loopback(settings.host):
            raise ValueError(f"BIKVIL_INGEST_AUTH=off is only allowed on a loopback host, not {settings.host!r}")
        return Auth(open=True)
    if settings.auth == "auto" and not settings.token and not settings.read_token and is_loopback(settings.host):
        return Auth(open=True)
    token = settings.token
    if not token:
        token = _stored_or_new(Path(settings.store_dir) / TOKEN_FILE)
        settings.token = token
    grants = {token: frozenset(SCOPES)}
    if settings.read_token:
        if settings.read_token == token:
            raise ValueError("BIKVIL_INGEST_READ_TOKEN must differ from BIKVIL_INGEST_TOKEN")
        grants[settings.read_token] = frozenset({"read"})
    return Auth(grants=grants)


def _stored_or_new(path: Path) -> str:
    """The token stored at ``path``, or a new one written there (0600) and logged once."""
    try:
        token = path.read_text().strip()
        if token:
            return token
    except FileNotFoundError:
        pass
    token = secrets.token_urlsafe(32)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    log.warning("no BIKVIL_INGEST_TOKEN given: generated the ingest token %s (kept in the data volume as "
                "ingest/%s; clients send 'Authorization: Bearer <token>')", token, TOKEN_FILE)
    return token


def local_token(env=None) -> str:
    """A client's token: BIKVIL_INGEST_TOKEN, else the one a local ingest generated under BIKVIL_DATA_DIR
    (readable by the same user), else ""."""
    from bikvil_shared.config import data_dir
    e = os.environ if env is None else env
    if e.get("BIKVIL_INGEST_TOKEN"):
        return e["BIKVIL_INGEST_TOKEN"]
    try:
        return (data_dir(e) / "ingest" / TOKEN_FILE).read_text().strip()
    except OSError:
        return ""


def require(scope: str):
    """A FastAPI dependency refusing (401/403) a request whose Bearer token does not grant ``scope``.

    The app's :class:`Auth` is ``request.app.state.auth`` (set by ``create_app``); an app without one refuses
    everything, so a router mounted elsewhere never runs open by mistake.
    """
    if scope not in SCOPES:
        raise ValueError(f"unknown scope {scope!r} (one of {', '.join(SCOPES)})")

    def dependency(request: Request) -> None:
        auth: Auth | None = getattr(request.app.state, "auth", None)
        (auth or Auth()).check(request.headers.get("authorization"), scope)

    dependency.__name__ = f"require_{scope}"
    return dependency
