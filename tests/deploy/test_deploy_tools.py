"""The small deployment tools without Docker: health check (real router), router mesh peers, compose runner."""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"bikvil_deploy_{name}", ROOT / "deploy" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


health = _load("healthcheck")
mesh = _load("router_mesh")
sdk = _load("compose_sdk")


def test_healthcheck_sees_own_token_only(router):
    env = {"BIKVIL_ZENOH_CONNECT": router, "BIKVIL_ZENOH_MODE": "client", "BIKVIL_INSTANCE": "learner-box1"}
    bus = Bus("learner", BusConfig(mode="client", connect=[router]), instance="learner-box1")
    try:
        ok, msg = health.check("learner", env)
        assert ok, msg
        # another instance of the same service is not this container's
        ok, msg = health.check("learner", dict(env, BIKVIL_INSTANCE="learner-box2"))
        assert not ok and "bikvil/alive/learner/learner-box2" in msg and "learner-box1" in msg
    finally:
        bus.close()
    ok, msg = health.check("learner", env, health.HealthSettings(reply_timeout_s=1.0))
    assert not ok, "a closed service must turn unhealthy"


def test_healthcheck_unreachable_router_is_unhealthy_with_reason():
    ok, msg = health.check("ingest", {"BIKVIL_ZENOH_CONNECT": "tcp/127.0.0.1:1", "BIKVIL_ZENOH_MODE": "client"})
    assert not ok and "cannot join the bus at tcp/127.0.0.1:1" in msg


def test_healthcheck_instance_default_matches_entrypoint(monkeypatch):
    import socket

    monkeypatch.delenv("BIKVIL_INSTANCE", raising=False)
    assert health.own_instance("tracking") == f"tracking-{socket.gethostname()}"
    entry = (ROOT / "deploy" / "entrypoint.sh").read_text()
    assert '${BIKVIL_SERVICE}-$(hostname)' in entry


def test_router_mesh_peers_skip_self():
    peers = mesh.peer_endpoints("localhost", 7447, own_ip="127.0.0.1")
    assert "tcp/127.0.0.1:7447" not in peers
    assert mesh.peer_endpoints("localhost", 7447, own_ip=None)[0].startswith("tcp/")
    assert mesh.peer_endpoints("no-such-host.invalid", 7447, None) == []
    assert mesh.peer_endpoints("", 7447, None) == []


def test_compose_interpolation_and_durations():
    doc = {"a": "${X:-7447}:7447", "b": ["${Y}", "${Z:-d}"], "c": {"d": "${X:-1}"}}
    assert sdk.interpolate(doc, {"X": "9000"}) == {"a": "9000:7447", "b": ["", "d"], "c": {"d": "9000"}}
    assert sdk.interpolate(doc, {}) ["a"] == "7447:7447"
    assert sdk.duration_s("1m30s") == 90 and sdk.duration_s("500ms") == 0.5 and sdk.duration_s(3) == 3
    with pytest.raises(sdk.ComposeError, match="bad duration"):
        sdk.duration_s("ten seconds")


def test_compose_file_loads_in_dependency_order():
    proj = sdk.Project.load(ROOT / "docker-compose.yml", "t", {"BASE_IMAGE": "bikvil/base:bookworm"})
    order = proj.order()
    assert order[:2] == ["cert-init", "router"] and set(order) == {"cert-init", "router", "ingest", "tracking",
                                                                   "handpose", "learner", "controller", "recorder",
                                                                   "foxglove"}
    assert proj.order(["learner"]) == ["cert-init", "router", "learner"]
    assert proj.services["tracking"].spec["build"]["args"]["BASE_IMAGE"] == "bikvil/base:bookworm"
    assert proj.services["ingest"].spec["ports"] == ["127.0.0.1:8080:8080"]    # loopback unless published wider
    for n in order[1:]:  # every service: a health check, a restart policy, the router as its bus (TLS)
        s = proj.services[n].spec
        assert s["healthcheck"]["test"][0] == "CMD" and s["restart"] == "unless-stopped"
        if n != "router":
            assert s["environment"]["BIKVIL_ZENOH_CONNECT"] == "tls/router:7447"
            assert s["environment"]["BIKVIL_TLS_DIR"] == "/certs" and f"certs-{n}:/certs:ro" in s["volumes"]
            assert "/opt/bikvil/healthcheck.py" in s["healthcheck"]["test"]


def test_compose_runner_refuses_what_it_does_not_understand(tmp_path):
    bad = tmp_path / "c.yml"
    bad.write_text(yaml.safe_dump({"services": {"x": {"image": "i", "privileged": True}}}))
    with pytest.raises(sdk.ComposeError, match="service x: key 'privileged'"):
        sdk.Project.load(bad)
    cyc = tmp_path / "d.yml"
    cyc.write_text(yaml.safe_dump({"services": {"a": {"image": "i", "depends_on": ["b"]},
                                                "b": {"image": "i", "depends_on": ["a"]}}}))
    with pytest.raises(sdk.ComposeError, match="cycle"):
        sdk.Project.load(cyc).order()


def _project(env: dict | None = None):
    return sdk.Project.load(ROOT / "docker-compose.yml", "t", {"BASE_IMAGE": "bikvil/base:bookworm", **(env or {})})


def test_compose_hardens_every_service():
    for n, svc in _project().services.items():
        s = svc.spec
        assert s["read_only"] is True and s["cap_drop"] == ["ALL"], n
        assert "no-new-privileges:true" in s["security_opt"], n
        assert any(t.split(":")[0] == "/tmp" for t in s["tmpfs"]), f"{n}: no tmpfs /tmp"
        assert re.fullmatch(r"\d+[mg]", str(s["mem_limit"])), f"{n}: memory limit {s.get('mem_limit')!r}"
        kw = sdk.hardening(s)                       # what the SDK runner passes on
        assert kw["read_only"] and kw["cap_drop"] == ["ALL"] and "/tmp" in kw["tmpfs"] and kw["mem_limit"]
    # and no image runs as root: the Dockerfile's final stage switches to the unprivileged user
    docker = (ROOT / "deploy" / "Dockerfile").read_text()
    assert re.search(r"^USER 10001:10001$", docker, re.M) and "useradd --system --uid 10001" in docker


def test_compose_ports_are_loopback_unless_published_wider():
    for env, addr in (({}, "127.0.0.1"), ({"BIKVIL_PUBLISH_ADDR": "0.0.0.0"}, "0.0.0.0")):
        proj = _project(env)
        for n in ("router", "ingest", "foxglove"):
            (port,) = proj.services[n].spec["ports"]
            cont, (ip, host) = sdk.port_binding(port)
            assert ip == addr and host == int(cont), f"{n}: {port}"
        assert all("ports" not in s.spec for n, s in proj.services.items()
                   if n not in ("router", "ingest", "foxglove"))
    assert sdk.port_binding("7447:7447") == ("7447", 7447)
    with pytest.raises(sdk.ComposeError, match="IP:]HOST:CONTAINER"):
        sdk.port_binding("7447")


#: every variable the README and deploy/README.md document for the stack, the service it reaches, its variable there
PASSED = {"BIKVIL_PLANT": ("controller", "mujoco"), "BIKVIL_HEARTBEAT_TIMEOUT": ("controller", "0.5"),
          "BIKVIL_LOG_LEVEL": ("learner", "DEBUG"), "BIKVIL_INGEST_TOKEN": ("ingest", "s3cret"),
          "BIKVIL_TRACKING_SHARE_BY": ("tracking", "task"), "BIKVIL_RECORD_MAX_MB": ("recorder", "64"),
          "BIKVIL_RECORD_MAX_AGE_S": ("recorder", "600"), "BIKVIL_RECORD_FLUSH_S": ("recorder", "1"),
          "BIKVIL_RECORD_KEEP_MB": ("recorder", "100"), "BIKVIL_RECORD_KEEP_AGE_S": ("recorder", "86400")}


def test_compose_passes_every_documented_variable_through():
    proj = _project({k: v for k, (_, v) in PASSED.items()})
    for var, (svc, value) in PASSED.items():
        assert str(proj.services[svc].spec["environment"].get(var)) == value, f"{var} does not reach {svc}"
    assert all(s.spec["environment"]["BIKVIL_LOG_LEVEL"] == "DEBUG" for s in proj.services.values())
    # the defaults (no variable set) are those the services document
    env = _project().services["recorder"].spec["environment"]
    assert (env["BIKVIL_RECORD_MAX_MB"], env["BIKVIL_RECORD_KEEP_MB"], env["BIKVIL_RECORD_KEEP_AGE_S"]) == \
        ("512", "4096", "604800")
    assert _project().services["controller"].spec["environment"]["BIKVIL_PLANT"] == "kinematic"
    header = (ROOT / "docker-compose.yml").read_text().split("version:")[0]
    for var in PASSED:
        assert var in header, f"{var} is not listed in docker-compose.yml's header"


def test_compose_volumes_are_all_used_and_writers_have_one():
    proj = _project()
    mounted = {v.split(":")[0]: n for n, s in proj.services.items() for v in s.spec.get("volumes", [])}
    assert set(mounted) == set(proj.volumes), f"declared but unused: {set(proj.volumes) - set(mounted)}"
    for writer in ("ingest", "tracking", "learner", "recorder"):     # these write under BIKVIL_DATA_DIR
        assert writer in mounted.values(), f"{writer} writes /data, which is read-only without a volume"
    assert "runs" not in proj.volumes


def test_dockerfile_builds_only_the_stages_the_image_needs():
    """The legacy builder builds every stage before the target: each stage must be one the image is made of."""
    text = (ROOT / "deploy" / "Dockerfile").read_text()
    stages = re.findall(r"^FROM\s+(\S+)(?:\s+AS\s+(\S+))?", text, re.M | re.I)
    names = [n for _, n in stages]
    needed = set()
    parents = {n: base for base, n in stages}
    copies = re.findall(r"COPY\s+--from=(\S+)", text)
    for base, _ in stages[-1:]:
        todo = [base] + copies
        while todo:
            x = todo.pop()
            if x in parents and x not in needed:
                needed.add(x)
                todo.append(parents[x])
    assert set(n for n in names if n) <= needed, f"stages no image needs: {set(names) - needed - {''}}"
    assert "ARG SERVICE" in text and "wheelhouse/img/${SERVICE}/" in text and "wheelhouse/code/${SERVICE}/" in text


@pytest.mark.skipif(not shutil.which("docker-compose"), reason="docker-compose (v1) is not installed")
def test_compose_v1_accepts_the_file():
    r = subprocess.run(["docker-compose", "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
                       capture_output=True, text=True, env={"PATH": os.environ["PATH"]})
    assert r.returncode == 0, r.stderr
