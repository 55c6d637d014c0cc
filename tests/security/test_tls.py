"""TLS with mutual authentication against a real router: who can open a session at all."""
from __future__ import annotations

import json
import subprocess

import pytest
import zenoh
from helpers import wait_for

from bikvil_shared import pki, tls


def _raw_client(endpoint: str, tls_section: dict | None) -> zenoh.Session:
    """A Zenoh client that is not part of the project (plain zenoh config, no bikvil code)."""
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if tls_section is not None:
        c.insert_json5("transport/link/tls", json.dumps(tls_section))
    return zenoh.open(c)


def test_certificates_are_complete_and_private(certs):
    names = {p.name for p in certs.iterdir()}
    for role in pki.ROLES:
        assert {f"{role}.crt", f"{role}.key"} <= names
        assert (certs / f"{role}.key").stat().st_mode & 0o077 == 0, f"{role}.key readable by others"
    assert "ca.crt" in names and (certs / "ca.key").stat().st_mode & 0o077 == 0
    from cryptography import x509
    from cryptography.x509.oid import NameOID
    cert = x509.load_pem_x509_certificate((certs / "learner.crt").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "learner"
    # valid chain (openssl is the independent judge)
    r = subprocess.run(["openssl", "verify", "-CAfile", str(certs / "ca.crt"), str(certs / "viewer.crt")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr


def test_rewrite_keeps_existing_and_renew_rotates(tmp_path):
    first = pki.write(tmp_path, ("viewer",))
    assert "ca.key" in first and "viewer.crt" in first
    before = (tmp_path / "viewer.crt").read_bytes()
    assert pki.write(tmp_path, ("viewer",)) == []                       # idempotent (compose's cert-init)
    assert pki.write(tmp_path, ("viewer",), renew=True) == ["viewer.crt", "viewer.key"]
    assert (tmp_path / "viewer.crt").read_bytes() != before


def test_client_without_certificate_cannot_connect(secure_router, certs):
    with pytest.raises(zenoh.ZError):
        _raw_client(secure_router, {"root_ca_certificate": str(certs / "ca.crt")})   # TLS, but no certificate
    with pytest.raises(zenoh.ZError):
        _raw_client(secure_router.replace("tls/", "tcp/"), None)                   # plain TCP to the TLS port


def test_certificate_from_another_ca_is_refused(secure_router, certs, foreign_certs, role_bus):
    f = foreign_certs
    with pytest.raises(zenoh.ZError):   # a foreign operator certificate, trusting our CA
        _raw_client(secure_router, {"root_ca_certificate": str(certs / "ca.crt"),
                                    "connect_certificate": str(f / "operator.crt"),
                                    "connect_private_key": str(f / "operator.key")})
    with pytest.raises(zenoh.ZError):   # the same through the project's own bus
        role_bus.open("operator", certs=foreign_certs)
    ok = role_bus.open("viewer")         # while one of ours is let in
    assert wait_for(lambda: ok.session.info.routers_zid(), 5)


def test_tls_settings_refuse_what_cannot_be_secure(tmp_path, certs):
    s = tls.TlsSettings.from_env("ingest", {"BIKVIL_TLS_DIR": str(tmp_path)})
    with pytest.raises(tls.TlsError, match="missing ca.crt, ingest.crt, ingest.key"):
        s.files()
    assert tls.TlsSettings.from_env("x", {}) is None
    s = tls.TlsSettings.from_env("x", {"BIKVIL_TLS_DIR": str(tmp_path), "BIKVIL_TLS_VERIFY_NAME": "off"})
    assert s.role == "x" and s.verify_name is False and s.access is None
    with pytest.raises(ValueError, match="BIKVIL_TLS_VERIFY_NAME='maybe' is not a boolean"):
        tls.TlsSettings.from_env("x", {"BIKVIL_TLS_DIR": str(tmp_path), "BIKVIL_TLS_VERIFY_NAME": "maybe"})
    assert tls.secure_endpoints(["tcp/router:7447", "tls/a:1"]) == ["tls/router:7447", "tls/a:1"]
    with pytest.raises(tls.TlsError, match="udp/"):
        tls.secure_endpoints(["udp/a:1"])
    s = tls.TlsSettings.from_env("router", {"BIKVIL_TLS_DIR": str(certs), "BIKVIL_TLS_ACCESS": str(tmp_path / "no")})
    assert s.access_file().name == "access.json5"      # falls back to the rules of deploy/zenoh
    link = tls.link_config(tls.TlsSettings(certs, "learner"), "client")
    assert link["enable_mtls"] is True and link["verify_name_on_connect"] is True
    assert link["connect_certificate"].endswith("learner.crt")
