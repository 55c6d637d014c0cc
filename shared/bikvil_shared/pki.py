"""The bus's certificates: one private CA and a certificate per role (``bikvil certs``, compose's cert-init).

Every Zenoh link is TLS with mutual authentication (:mod:`bikvil_shared.tls`); the access rules
(``deploy/zenoh/access.json5``) name subjects by the certificate's common name, so **the CN is the role**:
``ingest.crt`` has CN ``ingest``. Operators are roles too (CN ``operator`` by default; more operators get
their own names, e.g. ``operator-alice``), the controller takes the operator of a command from that CN.

Layout written by :func:`write`::

    ca.crt            the CA certificate (public; every node trusts it)
    ca.key            the CA key (0600; keep it offline: it signs new certificates)
    <role>.crt/.key   a role's certificate (signed by the CA) and private key (0600)

Keys are EC P-256 (ECDSA-SHA256); certificates are valid ``days`` days (default 825, the CA 3650). Every leaf
has serverAuth and clientAuth usages and the SANs ``<role>``, ``localhost``, ``127.0.0.1`` plus ``hosts``
(the router's DNS names in compose and k8s), so any role can listen (peer mode) or connect.
Needs the ``cryptography`` package (extra ``bikvil-shared[pki]``).
"""
from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import sys
from pathlib import Path

#: operator and viewer (people), the router, one per service, the live Foxglove bridge and a real robot's bridge
ROLES = ("operator", "viewer", "router", "ingest", "tracking", "handpose", "learner", "controller", "recorder",
         "foxglove", "bridge")
#: DNS names the router is reached by (compose service name, k8s Services)
ROUTER_HOSTS = ("router", "bikvil-router", "bikvil-router.bikvil.svc.cluster.local",
                "bikvil-router-mesh.bikvil.svc.cluster.local")
CA_DAYS, LEAF_DAYS = 3650, 825


def _key():
    from cryptography.hazmat.primitives.asymmetric import ec
    return ec.generate_private_key(ec.SECP256R1())


def _pem_key(key) -> bytes:
    from cryptography.hazmat.primitives import serialization
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _pem_cert(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization
    return cert.public_bytes(serialization.Encoding.PEM)


def make_ca(name: str = "bikvil bus CA", days: int = CA_DAYS):
    """(key, certificate) of a new self-signed CA."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import NameOID
    key = _key()
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def make_leaf(ca_key, ca_cert, role: str, hosts: tuple[str, ...] = (), days: int = LEAF_DAYS):
    """(key, certificate) of ``role`` (CN = role) signed by the CA."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    from .topics import check_name
    check_name("role", role)
    key = _key()
    now = dt.datetime.now(dt.timezone.utc)
    names: list = []
    for h in dict.fromkeys((role, "localhost", *hosts)):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    names.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, role)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=True, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return key, cert


def _write(path: Path, data: bytes, secret: bool) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _load_ca(out: Path):
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    cert = x509.load_pem_x509_certificate((out / "ca.crt").read_bytes())
    key = serialization.load_pem_private_key((out / "ca.key").read_bytes(), None)
    return key, cert


def write(out: Path, roles: tuple[str, ...] = ROLES, hosts: tuple[str, ...] = (), days: int = LEAF_DAYS,
          renew: bool = False) -> list[str]:
    """Write the CA (when ``out`` has none) and every role's certificate missing there (all of them with
    ``renew``, signed by the existing CA: rotation without re-distributing ca.crt). Returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o755)
    written = []
    if (out / "ca.crt").exists() and (out / "ca.key").exists():
        ca_key, ca_cert = _load_ca(out)
    else:
        ca_key, ca_cert = make_ca()
        _write(out / "ca.key", _pem_key(ca_key), True)
        _write(out / "ca.crt", _pem_cert(ca_cert), False)
        written += ["ca.crt", "ca.key"]
        renew = True   # a new CA invalidates every older certificate in the folder
    for role in roles:
        if not renew and (out / f"{role}.crt").exists() and (out / f"{role}.key").exists():
            continue
        extra = tuple(hosts) + (ROUTER_HOSTS if role == "router" else ())
        key, cert = make_leaf(ca_key, ca_cert, role, extra, days)
        _write(out / f"{role}.key", _pem_key(key), True)
        _write(out / f"{role}.crt", _pem_cert(cert), False)
        written += [f"{role}.crt", f"{role}.key"]
    return written


def split(src: Path, dest: Path, owner: tuple[int, int] | None = None) -> list[str]:
    """Give every role folder ``dest/<role>/`` that exists (one volume per service in compose) ``ca.crt`` and
    that role's pair only, so a container holds no other role's key and never the CA's. Files are replaced
    atomically (rotation); keys 0600, owned by ``owner`` (uid, gid) when given."""
    src, dest, done = Path(src), Path(dest), []
    for d in sorted(p for p in dest.iterdir() if p.is_dir()):
        role = d.name
        if d.resolve() == src.resolve() or not (src / f"{role}.crt").is_file():
            continue
        for name, secret in (("ca.crt", False), (f"{role}.crt", False), (f"{role}.key", True)):
            tmp = d / f".{name}.tmp"
            tmp.unlink(missing_ok=True)
            _write(tmp, (src / name).read_bytes(), secret)
            if owner:
                os.chown(tmp, *owner)
            os.replace(tmp, d / name)
        if owner:
            os.chown(d, *owner)
        done.append(role)
    return done


def main(argv: list[str] | None = None) -> int:
    """``python -m bikvil_shared.pki --out DIR``: what compose's cert-init runs (idempotent)."""
    ap = argparse.ArgumentParser(prog="bikvil-certs", description="write the bus's CA and role certificates")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--role", action="append", default=[], help="extra roles (e.g. operator-alice)")
    ap.add_argument("--host", action="append", default=[], help="extra DNS name or IP of every certificate")
    ap.add_argument("--days", type=int, default=LEAF_DAYS)
    ap.add_argument("--renew", action="store_true", help="re-issue every role certificate with the same CA")
    ap.add_argument("--split", type=Path, help="copy ca.crt and each role's pair into the role folders there")
    ap.add_argument("--owner", default="", help="uid:gid of the split copies (the containers' service user)")
    a = ap.parse_args(argv)
    uid, _, gid = a.owner.partition(":")
    owner = (int(uid), int(gid or uid)) if a.owner else None
    try:
        done = write(a.out, tuple(dict.fromkeys(ROLES + tuple(a.role))), tuple(a.host), a.days, a.renew)
        shared = split(a.out, a.split, owner) if a.split else []
    except (OSError, ValueError) as e:
        print(f"bikvil certs: {e}", file=sys.stderr)
        return 1
    print(f"bikvil certs: {a.out}: " + (f"wrote {', '.join(done)}" if done else "all certificates present")
          + (f"; role folders: {', '.join(shared)}" if shared else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
