"""Compose and k8s run secure by default: certificates from cert-init / Secrets, TLS on every link, the router
with the rules, a NetworkPolicy, ingest not a NodePort, and no private key anywhere in the repository."""
from __future__ import annotations

import subprocess

import yaml
from sec_helpers import ROOT
from typer.testing import CliRunner


def _docs(path):
    return [d for d in yaml.safe_load_all(path.read_text()) if d]


def test_compose_is_secure_by_default():
    c = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    init = c["cert-init"]
    assert "bikvil_shared.pki" in init["command"] and init["restart"] == "no"
    assert "tls/0.0.0.0:7447" in c["router"]["command"] and "certs-router:/certs:ro" in c["router"]["volumes"]
    for name, svc in c.items():
        if name in ("cert-init", "router"):
            continue
        env = svc["environment"]
        assert env["BIKVIL_TLS_DIR"] == "/certs" and env["BIKVIL_ZENOH_CONNECT"].startswith("tls/"), name
        assert f"certs-{name}:/certs:ro" in svc["volumes"], name
        assert "cert-init" in svc["depends_on"], name
        assert all(not v.startswith("certs-ca") for v in svc["volumes"]), f"{name} must not see the CA's key"
    assert "BIKVIL_INGEST_TOKEN" in c["ingest"]["environment"]


def test_k8s_takes_certificates_from_secrets_and_limits_connections():
    k8s = ROOT / "deploy" / "k8s"
    for name in ("router", "ingest", "tracking", "handpose", "learner", "controller", "recorder"):
        w = next(d for d in _docs(k8s / f"{name}.yaml") if d["kind"] in ("Deployment", "DaemonSet"))
        pod = w["spec"]["template"]["spec"]
        secrets = {v["name"]: v["secret"]["secretName"] for v in pod["volumes"] if "secret" in v}
        assert secrets == {"certs": f"bikvil-certs-{name}"}, name
        env = {e["name"]: e.get("value") for e in pod["containers"][0]["env"]}
        assert env["BIKVIL_TLS_DIR"] == "/certs", name
        assert name == "router" or env["BIKVIL_ZENOH_CONNECT"].startswith("tls/"), name
    svc = next(d for d in _docs(k8s / "ingest.yaml") if d["kind"] == "Service")
    assert svc["spec"]["type"] == "ClusterIP"
    pols = {d["metadata"]["name"]: d for d in _docs(k8s / "networkpolicy.yaml")}
    assert pols["default-deny-ingress"]["spec"]["podSelector"] == {}
    assert pols["router-from-bikvil"]["spec"]["ingress"][0]["ports"] == [{"port": 7447, "protocol": "TCP"}]
    assert "networkpolicy.yaml" in (k8s / "kustomization.yaml").read_text()


def test_no_private_key_is_committed():
    r = subprocess.run(["git", "grep", "-l", "PRIVATE KEY-----", "--", ".", ":!tests/security"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.stdout.strip() == "", f"private keys in the repository: {r.stdout}"


def test_bikvil_certs_command_and_global_certs_option(tmp_path):
    from bikvil_cli.main import _register, app
    _register()
    r = CliRunner().invoke(app, ["certs", "--out", str(tmp_path), "--role", "operator-alice"])
    assert r.exit_code == 0, r.output
    assert "wrote ca.crt" in r.output and "operator-alice" in r.output and "--operator operator-alice" in r.output
    assert (tmp_path / "operator-alice.key").stat().st_mode & 0o077 == 0
    r = CliRunner().invoke(app, ["--certs", str(tmp_path), "--role", "nobody", "status"])
    assert r.exit_code == 2 and "missing nobody.crt, nobody.key" in r.output
