"""TLS with mutual authentication on every Zenoh link, and the router's access rules.

Set ``BIKVIL_TLS_DIR`` to a folder written by ``bikvil certs`` (``ca.crt``, ``<role>.crt``, ``<role>.key``)
and every session of this process (service, router, health check, CLI) joins the bus over TLS:

- its certificate is ``<role>.crt`` (``BIKVIL_TLS_ROLE``, else ``BIKVIL_SERVICE``, else the service name);
  the certificate's common name is the subject the router's access rules know it by;
- it trusts only ``ca.crt`` and requires the other side's certificate (``enable_mtls``), so a client without a
  certificate, or with one from another CA, cannot open a session;
- every ``tcp/`` endpoint becomes ``tls/`` and no other link protocol is accepted
  (``transport/link/protocols = ["tls"]``), so no plain link can exist next to the secure ones;
- every session but a router's is a client of a router (a ``peer`` becomes a ``client``, without listeners or
  multicast scouting): only routers enforce the access rules, peers talking directly would bypass them;
- clients check the router's name against its certificate (``BIKVIL_TLS_VERIFY_NAME``, default on; routers
  meshing by pod IP do not, their peers are authenticated by the CA all the same).

A router also loads the access rules ``BIKVIL_TLS_ACCESS`` (default ``<BIKVIL_TLS_DIR>/access.json5`` when that
exists, else ``deploy/zenoh/access.json5`` of the source tree; see :mod:`bikvil_shared.access`). A router
with TLS but no rules refuses to start: encryption without access control would let every certificate
holder drive the robot.

| variable | meaning | default |
|---|---|---|
| BIKVIL_TLS_DIR | folder of ca.crt and the role's certificate; TLS on when set | (plain TCP) |
| BIKVIL_TLS_ROLE | which ``<role>.crt``/``.key`` to use | BIKVIL_SERVICE, else the service |
| BIKVIL_TLS_VERIFY_NAME | clients check the router's name in its certificate | 1 |
| BIKVIL_TLS_ACCESS | the router's access rules (json5) | see above |
"""
from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from . import settings

log = logging.getLogger("bikvil.tls")

#: the rules file of the source tree (images copy it to /opt/bikvil/zenoh/access.json5)
REPO_ACCESS = Path(__file__).resolve().parents[2] / "deploy" / "zenoh" / "access.json5"
IMAGE_ACCESS = Path("/opt/bikvil/zenoh/access.json5")


class TlsError(ValueError):
    """The TLS configuration cannot be used (a missing certificate, an unreadable rules file)."""


@dataclass
class TlsVariables:
    """``BIKVIL_TLS_*`` as the shared loader reads them (:func:`bikvil_shared.settings.load`, service ``tls``)."""

    dir: str = ""                 #: BIKVIL_TLS_DIR: the certificates' folder; empty = plain TCP
    role: str = ""                #: BIKVIL_TLS_ROLE: which certificate (else BIKVIL_SERVICE, else the service)
    verify_name: bool = True      #: BIKVIL_TLS_VERIFY_NAME: clients check the router's name in its certificate
    access: str = ""              #: BIKVIL_TLS_ACCESS: the router's access rules (json5)


@dataclass
class TlsSettings:
    """Where the certificates are and which one this process uses."""

    dir: Path
    role: str
    verify_name: bool = True
    access: Path | None = None

    @classmethod
    def from_env(cls, service: str = "", env: Mapping[str, str] | None = None) -> "TlsSettings | None":
        """The settings of ``BIKVIL_TLS_*``; None when ``BIKVIL_TLS_DIR`` is not set (plain TCP). A bad value
        (e.g. ``BIKVIL_TLS_VERIFY_NAME=maybe``) raises a SettingsError naming the variable."""
        e = os.environ if env is None else env
        v = settings.load(TlsVariables, "tls", e)
        if not v.dir.strip():
            return None
        role = v.role.strip() or e.get("BIKVIL_SERVICE", "").strip() or service
        return cls(Path(v.dir.strip()), role, v.verify_name, Path(v.access.strip()) if v.access.strip() else None)

    def files(self) -> dict[str, Path]:
        """ca, cert and key of the role; TlsError naming what is missing."""
        if not self.role:
            raise TlsError("BIKVIL_TLS_DIR is set but no role: set BIKVIL_TLS_ROLE (e.g. operator)")
        out = {"ca": self.dir / "ca.crt", "cert": self.dir / f"{self.role}.crt", "key": self.dir / f"{self.role}.key"}
        missing = [p.name for p in out.values() if not p.is_file()]
        if missing:
            raise TlsError(f"BIKVIL_TLS_DIR={self.dir}: missing {', '.join(missing)} (run `bikvil certs --out "
                           f"{self.dir}`; roles are the certificate names)")
        return out

    def access_file(self) -> Path:
        for p in (self.access, self.dir / "access.json5", IMAGE_ACCESS, REPO_ACCESS):
            if p is not None and p.is_file():
                return p
        raise TlsError("a TLS router needs access rules: set BIKVIL_TLS_ACCESS to deploy/zenoh/access.json5")


def link_config(t: TlsSettings, mode: str) -> dict:
    """The ``transport/link/tls`` section: trust ``ca.crt`` only, present the role's certificate both when
    listening and when connecting, require the peer's certificate (mTLS)."""
    f = t.files()
    return {"root_ca_certificate": str(f["ca"]),
            "listen_certificate": str(f["cert"]), "listen_private_key": str(f["key"]),
            "connect_certificate": str(f["cert"]), "connect_private_key": str(f["key"]),
            "enable_mtls": True, "verify_name_on_connect": bool(t.verify_name and mode != "router")}


_TCP = re.compile(r"^tcp/")


def secure_endpoints(endpoints: list[str]) -> list[str]:
    """``tcp/host:port`` → ``tls/host:port``; any other protocol but tls is a TlsError."""
    out = []
    for ep in endpoints:
        ep = _TCP.sub("tls/", ep)
        if not ep.startswith("tls/"):
            raise TlsError(f"endpoint {ep!r}: with BIKVIL_TLS_DIR only tls/ (or tcp/, made tls/) endpoints are used")
        out.append(ep)
    return out


def load_access(path: Path) -> dict:
    """The ``access_control`` section of a rules file (json5 written by :mod:`bikvil_shared.access`)."""
    from .access import parse_rules_file
    try:
        return parse_rules_file(path.read_text())
    except (OSError, ValueError) as e:
        raise TlsError(f"access rules {path}: {e}") from None


def apply(c, mode: str, connect: list[str], listen: list[str], t: TlsSettings | None) -> tuple[list[str], list[str]]:
    """Make the zenoh.Config ``c`` TLS-only with mutual authentication (and, for a router, the access rules);
    returns the (connect, listen) endpoints to use. Nothing changes when ``t`` is None."""
    if t is None:
        return connect, listen
    c.insert_json5("transport/link/tls", json.dumps(link_config(t, mode)))
    c.insert_json5("transport/link/protocols", json.dumps(["tls"]))
    if mode == "router":
        path = t.access_file()
        c.insert_json5("access_control", json.dumps(load_access(path)))
        log.info("router: TLS with mTLS as %s, access rules %s", t.role, path)
        return secure_endpoints(connect), secure_endpoints(listen)
    # only routers enforce the access rules: a peer talking to other peers directly would bypass them, so on a
    # secure bus every other session is a client of a router (and listens on nothing)
    c.insert_json5("mode", json.dumps("client"))
    c.insert_json5("scouting/multicast/enabled", "false")
    return secure_endpoints(connect), []
