"""deploy/k8s: every manifest parses, and the manifests agree with each other and with docker-compose.yml."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
K8S = ROOT / "deploy" / "k8s"
NS = "bikvil"
SERVICES = ["ingest", "tracking", "handpose", "learner", "controller", "recorder"]


def _docs() -> list[tuple[str, dict]]:
    out = []
    for f in sorted(K8S.glob("*.yaml")):
        for d in yaml.safe_load_all(f.read_text()):
            if d:
                out.append((f.name, d))
    return out


DOCS = _docs()


def _kind(kind: str) -> dict[str, dict]:
    return {d["metadata"]["name"]: d for _, d in DOCS if d["kind"] == kind}


def _compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _expand(s: str) -> str:
    """Compose interpolation with the defaults: ${VAR:-default} → default."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", s)


def _env(container: dict) -> dict[str, object]:
    return {e["name"]: e.get("value", e.get("valueFrom")) for e in container.get("env", [])}


def _workloads() -> dict[str, dict]:
    return {**_kind("Deployment"), **_kind("DaemonSet")}


def test_every_manifest_parses_and_is_listed_in_kustomization():
    assert DOCS, "no manifests in deploy/k8s"
    kust = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    listed = set(kust["resources"])
    files = {f.name for f in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    assert listed == files, f"kustomization.yaml lists {sorted(listed ^ files)} wrongly"
    for name, d in DOCS:
        assert {"apiVersion", "kind"} <= set(d), f"{name}: a document without apiVersion/kind"
        if d["kind"] not in ("Kustomization", "Namespace"):
            assert d["metadata"].get("namespace") == NS, f"{name}: {d['kind']} {d['metadata']['name']} not in {NS}"
    assert NS in _kind("Namespace")


def test_a_router_per_node_meshing_through_a_headless_service():
    ds = _kind("DaemonSet")["router"]
    c = ds["spec"]["template"]["spec"]["containers"][0]
    env = _env(c)
    mesh_host = env["BIKVIL_ROUTER_MESH"].split(".")[0]
    mesh = _kind("Service")[mesh_host]
    assert mesh["spec"]["clusterIP"] == "None" and mesh["spec"]["publishNotReadyAddresses"] is True
    assert env["POD_IP"] == {"fieldRef": {"fieldPath": "status.podIP"}}  # router_mesh.py skips itself
    assert "/opt/bikvil/router_mesh.py" in c["command"]
    assert any(p["containerPort"] == 7447 for p in c["ports"])
    assert "bikvil_router.health" in " ".join(c["readinessProbe"]["exec"]["command"])


def test_every_deployment_connects_to_its_nodes_router():
    services = _kind("Service")
    router_pods = _kind("DaemonSet")["router"]["spec"]["template"]["metadata"]["labels"]
    for name, dep in _kind("Deployment").items():
        for c in dep["spec"]["template"]["spec"]["containers"]:
            env = _env(c)
            assert env.get("BIKVIL_ZENOH_MODE") == "client", f"{name}: must be a client of the router"
            m = re.fullmatch(r"tls/([a-z0-9-]+)\.([a-z0-9-]+)\.svc\.cluster\.local:(\d+)", env["BIKVIL_ZENOH_CONNECT"])
            assert m, f"{name}: BIKVIL_ZENOH_CONNECT={env['BIKVIL_ZENOH_CONNECT']!r} is not a router Service"
            svc = services[m.group(1)]
            assert m.group(2) == NS
            assert svc["spec"]["selector"].items() <= router_pods.items(), f"{name}: {m.group(1)} selects no router"
            assert svc["spec"].get("internalTrafficPolicy") == "Local", "services must reach their own node's router"
            assert int(m.group(3)) in [p["port"] for p in svc["spec"]["ports"]]
            assert env["BIKVIL_SERVICE"] == name and env["BIKVIL_DATA_DIR"] == "/data"


def _built() -> dict[str, dict]:
    """The compose services built from deploy/Dockerfile (the bikvil services); the foxglove live view (the ingest
    image) and cert-init (k8s: Secrets instead) are compose-only."""
    return {n: s for n, s in _compose()["services"].items() if "build" in s}


def test_images_and_commands_match_the_compose_file():
    compose = _built()
    work = _workloads()
    assert set(compose) == set(work), f"compose {sorted(compose)} vs k8s {sorted(work)}"
    tags = set()
    for name, svc in compose.items():
        c = work[name]["spec"]["template"]["spec"]["containers"][0]
        assert c["image"] == _expand(svc["image"]), f"{name}: k8s image {c['image']} ≠ compose {svc['image']}"
        assert svc["build"]["args"]["SERVICE"] == name and svc["build"]["dockerfile"] == "deploy/Dockerfile"
        tags.add(c["image"].rsplit(":", 1)[1])
        if name != "router":
            assert c["args"] == svc["command"], f"{name}: k8s runs {c['args']}, compose {svc['command']}"
            assert svc["environment"]["BIKVIL_ZENOH_CONNECT"] == "tls/router:7447"   # TLS on every link
            assert svc["environment"]["BIKVIL_ZENOH_MODE"] == "client"
    assert len(tags) == 1, f"image tags differ: {tags}"


def test_claimed_volumes_exist_and_single_writer():
    pvcs = _kind("PersistentVolumeClaim")
    claimed = set()
    for name, w in _workloads().items():
        for v in w["spec"]["template"]["spec"].get("volumes", []):
            if "persistentVolumeClaim" in v:
                claim = v["persistentVolumeClaim"]["claimName"]
                assert claim in pvcs, f"{name} claims {claim!r}, which no PersistentVolumeClaim defines"
                claimed.add(claim)
                if "ReadWriteOnce" in pvcs[claim]["spec"]["accessModes"]:
                    assert w["spec"]["replicas"] == 1 and w["spec"]["strategy"]["type"] == "Recreate", \
                        f"{name}: a ReadWriteOnce claim needs one replica and Recreate"
        mounts = {m["name"] for c in w["spec"]["template"]["spec"]["containers"] for m in c.get("volumeMounts", [])}
        vols = {v["name"] for v in w["spec"]["template"]["spec"].get("volumes", [])}
        assert mounts <= vols, f"{name} mounts undefined volumes {mounts - vols}"
    assert {"demos", "models", "mcap"} <= claimed, "demos, models and MCAP must be persistent"
    assert claimed == set(pvcs), f"unclaimed PVCs {set(pvcs) - claimed}"
    # the compose file keeps the same data in named volumes
    cvols = set(_compose()["volumes"])
    assert {"demos", "models", "mcap"} <= cvols


def test_labels_and_selectors_match():
    pods = {n: w["spec"]["template"]["metadata"]["labels"] for n, w in _workloads().items()}
    for name, w in _workloads().items():
        sel = w["spec"]["selector"]["matchLabels"]
        assert sel.items() <= pods[name].items(), f"{name}: selector {sel} does not match its pod labels"
        for other, labels in pods.items():
            if other != name:
                assert not sel.items() <= labels.items(), f"{name}'s selector also selects {other}'s pods"
    for name, svc in _kind("Service").items():
        sel = svc["spec"]["selector"]
        targets = [n for n, labels in pods.items() if sel.items() <= labels.items()]
        assert targets, f"Service {name} selects no pods"
        for n in targets:
            ports = [p for c in _workloads()[n]["spec"]["template"]["spec"]["containers"] for p in c.get("ports", [])]
            for sp in svc["spec"]["ports"]:
                assert any(sp["targetPort"] in (p["containerPort"], p.get("name")) for p in ports), \
                    f"Service {name}: targetPort {sp['targetPort']} is no container port of {n}"


def test_tracking_scales_out_and_ingest_is_exposed():
    dep = _kind("Deployment")
    assert dep["tracking"]["spec"]["replicas"] >= 2
    assert dep["tracking"]["spec"]["template"]["spec"]["topologySpreadConstraints"]
    ingest = _kind("Service")["ingest"]
    assert [p["port"] for p in ingest["spec"]["ports"]] == [8080]
    assert set(SERVICES) <= set(dep)


def _mebibytes(text: str) -> float:
    """A Kubernetes ("256Mi", "3Gi") or compose ("256m", "3g") memory size in MiB."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([KMG])i?", str(text), re.IGNORECASE)
    assert m, f"memory size {text!r}"
    return float(m.group(1)) * {"K": 1 / 1024, "M": 1, "G": 1024}[m.group(2).upper()]


def test_every_workload_is_hardened_with_a_memory_limit_matching_compose():
    """Non-root (the image's uid 10001), read-only root filesystem, no privilege escalation, no capabilities, a
    memory /tmp, and the memory limit of docker-compose.yml."""
    compose = _compose()["services"]
    for name, w in _workloads().items():
        pod = w["spec"]["template"]["spec"]
        sc = pod["securityContext"]
        assert sc["runAsNonRoot"] is True and sc["runAsUser"] == 10001 and sc["fsGroup"] == 10001, name
        for c in pod["containers"]:
            csc = c["securityContext"]
            assert csc["readOnlyRootFilesystem"] is True and csc["allowPrivilegeEscalation"] is False, name
            assert csc["capabilities"]["drop"] == ["ALL"], name
            limit = _mebibytes(c["resources"]["limits"]["memory"])
            assert limit == _mebibytes(compose[name]["mem_limit"]), f"{name}: k8s {limit} MiB vs compose"
            assert _mebibytes(c["resources"]["requests"]["memory"]) <= limit, name
            tmp = {m["name"] for m in c["volumeMounts"] if m["mountPath"] == "/tmp"}
            vols = {v["name"]: v for v in pod["volumes"]}
            assert tmp and all("emptyDir" in vols[t] for t in tmp), f"{name}: /tmp must be an emptyDir"


def test_settings_match_the_compose_defaults():
    """The variables compose passes to the controller and recorder have the same defaults in the manifests."""
    compose = _compose()["services"]
    work = _workloads()
    for name, keys in {"controller": ["BIKVIL_PLANT", "BIKVIL_HEARTBEAT_TIMEOUT"],
                       "recorder": ["BIKVIL_RECORD_MAX_MB", "BIKVIL_RECORD_MAX_AGE_S", "BIKVIL_RECORD_FLUSH_S",
                                    "BIKVIL_RECORD_KEEP_MB", "BIKVIL_RECORD_KEEP_AGE_S"],
                       "tracking": ["BIKVIL_TRACKING_SHARE_BY"]}.items():
        env = _env(work[name]["spec"]["template"]["spec"]["containers"][0])
        for k in keys:
            assert str(env.get(k)) == _expand(str(compose[name]["environment"][k])), f"{name}: {k}"


@pytest.mark.parametrize("bad", ["replicas", "claim", "connect"])
def test_the_checks_catch_broken_manifests(bad, monkeypatch):
    """The consistency checks are not vacuous: a broken copy of the manifests fails them."""
    import copy

    broken = copy.deepcopy(DOCS)
    deps = {d["metadata"]["name"]: d for _, d in broken if d["kind"] == "Deployment"}
    if bad == "replicas":
        deps["tracking"]["spec"]["replicas"] = 1
        check = test_tracking_scales_out_and_ingest_is_exposed
    elif bad == "claim":
        vol = next(v for v in deps["learner"]["spec"]["template"]["spec"]["volumes"] if "persistentVolumeClaim" in v)
        vol["persistentVolumeClaim"]["claimName"] = "nope"
        check = test_claimed_volumes_exist_and_single_writer
    else:
        deps["ingest"]["spec"]["template"]["spec"]["containers"][0]["env"][2]["value"] = "tcp/127.0.0.1:7447"
        check = test_every_deployment_connects_to_its_nodes_router
    monkeypatch.setitem(globals(), "DOCS", broken)
    with pytest.raises((AssertionError, KeyError)):
        check()
