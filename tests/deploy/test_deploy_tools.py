"""The small deployment tools without Docker: health check (real router), router mesh peers, compose runner."""
from __future__ import annotations

import importlib.util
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
    assert order[0] == "router" and set(order) == {"router", "ingest", "tracking", "handpose", "learner",
                                                   "controller", "recorder"}
    assert proj.order(["learner"]) == ["router", "learner"]
    assert proj.services["tracking"].spec["build"]["args"]["BASE_IMAGE"] == "bikvil/base:bookworm"
    assert proj.services["ingest"].spec["ports"] == ["8080:8080"]
    for n in order:  # every service: a health check, a restart policy, the router as its bus
        s = proj.services[n].spec
        assert s["healthcheck"]["test"][0] == "CMD" and s["restart"] == "unless-stopped"
        if n != "router":
            assert s["environment"]["BIKVIL_ZENOH_CONNECT"] == "tcp/router:7447"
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
