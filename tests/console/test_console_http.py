"""The console's routes on the real ingest app and a real bus: static files, tokens and scopes, every input
boundary of the commands, meshes, the heartbeat lease, revision history and graph refusals."""
from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient
from helpers import wait_for, wait_subscribed

from bikvil_proto.controller import Heartbeat
from bikvil_proto.model import Coordination, ObjectNode, TaskModel, TaskModelUpdate
from bikvil_shared import topics

TOKEN, READ = "operate-token-0123456789", "read-token-0123456789"
ROBOT = "armar6http"


@pytest.fixture
def app(make_bus, tmp_path, monkeypatch):
    from bikvil_ingest.http import create_app
    from bikvil_ingest.service import IngestService
    from bikvil_ingest.settings import IngestSettings

    monkeypatch.setenv("BIKVIL_CONSOLE_COMMAND_TIMEOUT_S", "0.5")
    monkeypatch.setenv("BIKVIL_CONSOLE_GRAPH_TIMEOUT_S", "0.5")
    monkeypatch.setenv("BIKVIL_CONSOLE_HEARTBEAT_LEASE_S", "0.3")
    settings = IngestSettings.from_env({"BIKVIL_DATA_DIR": str(tmp_path)}, token=TOKEN, read_token=READ,
                                       host="127.0.0.1")
    svc = IngestService(settings, make_bus("ingest-test"))
    application = create_app(svc)
    with TestClient(application) as c:
        c.hub = application.state.console
        c.bus = svc.bus
        yield c
    c.hub.stop()
    svc.stop()


def auth(token=TOKEN):
    return {"Authorization": f"Bearer {token}"}


def test_page_and_assets_need_no_token_and_stay_inside_the_static_folder(app):
    r = app.get("/")
    assert r.status_code == 200 and "bikvil console" in r.text and "https://" not in r.text   # no CDN
    for f in ("console/app.js", "console/view3d.js", "console/style.css", "console/vendor/three-bundle.min.js",
              "console/vendor/LICENSE-three.txt"):
        assert app.get("/" + f).status_code == 200, f
    for bad in ("console/../settings.py", "console/.hidden", "console/%2e%2e/http.py", "console/nope.js",
                "console/vendor/../../hub.py"):
        r = app.get("/" + bad)
        assert r.status_code == 404 and "Traceback" not in r.text, bad


def test_tokens_and_scopes(app):
    assert app.get("/v1/console/robot").status_code == 401
    assert app.get("/v1/console/robot", headers=auth("wrong")).status_code == 401
    assert app.get("/v1/console/robot", headers=auth(READ)).status_code == 200
    r = app.post(f"/v1/console/controller/{ROBOT}/command", json={"op": "estop"}, headers=auth(READ))
    assert r.status_code == 403 and "operate" in r.json()["message"]
    assert app.post(f"/v1/console/controller/{ROBOT}/heartbeat", headers=auth(READ)).status_code == 403


@pytest.mark.parametrize("body, status, error, where", [
    ({"op": "fly"}, 400, "bad_op", "op"),
    ({}, 400, "bad_op", "op"),
    ({"op": "load"}, 422, "missing_field", "task"),
    ({"op": "load", "task": "../x"}, 400, "bad_task", "task"),
    ({"op": "set_scene"}, 422, "missing_field", "scene"),
    ({"op": "set_scene", "scene": {"objects": [{"name": "cup"}]}}, 400, "bad_scene", "scene"),
    ({"op": "set_scene", "scene": "not a scene"}, 400, "bad_scene", "scene"),
    ([1, 2], 400, "bad_request", "body"),
])
def test_command_boundaries(app, body, status, error, where):
    r = app.post(f"/v1/console/controller/{ROBOT}/command", json=body, headers=auth())
    assert r.status_code == status, r.text
    assert r.json()["error"] == error and r.json()["where"] == where


def test_command_body_robot_and_absent_controller(app):
    r = app.post(f"/v1/console/controller/{ROBOT}/command", content=b"{nope", headers=auth())
    assert r.status_code == 400 and r.json()["error"] == "bad_json"
    r = app.post("/v1/console/controller/bad robot!/command", json={"op": "status"}, headers=auth())
    assert r.status_code == 400 and r.json()["error"] == "bad_robot"
    r = app.post(f"/v1/console/controller/{ROBOT}/command", json={"op": "status"}, headers=auth())
    assert r.status_code == 504 and "is it running" in r.json()["message"]


def test_robot_description_and_meshes(app):
    desc = app.get("/v1/console/robot", headers=auth()).json()
    assert desc["root"] == "world" and {"torso", "arm_t8_r0", "hand_fixed_r1"} <= set(desc["links"])
    urls = {m["url"] for ms in desc["links"].values() for m in ms}
    assert all(app.get(u, headers=auth()).status_code == 200 for u in urls)
    assert app.get("/v1/console/robot/meshes/torso.stl", headers=auth()).content[:5] != b""
    for bad in ("nope.stl", "torso.urdf", "..%2F..%2Fsetup.py", ".stl"):
        assert app.get(f"/v1/console/robot/meshes/{bad}", headers=auth()).status_code == 404, bad


def test_heartbeat_lease_starts_stops_and_runs_out(app, make_bus):
    beats = []
    sub = make_bus("hb-watch")
    key = topics.CONTROLLER_HEARTBEAT.all(robot=ROBOT)
    sub.subscribe(key, lambda k, m: beats.append(k), Heartbeat)
    assert wait_subscribed(app.bus, str(key).replace("*", "console"), 10)

    def stopped():
        n = len(beats)
        time.sleep(0.2)          # the subject: no new beat over 10 periods means the heartbeat stopped (polled)
        return len(beats) == n

    assert app.post(f"/v1/console/controller/{ROBOT}/heartbeat", headers=auth()).json()["lease_s"] == 0.3
    assert wait_for(lambda: len(beats) >= 5, timeout=10)
    assert all(topics.CONTROLLER_HEARTBEAT.parse(k)["operator"] == "console" for k in beats)
    assert wait_for(stopped, timeout=10), "the lease did not run out"
    app.post(f"/v1/console/controller/{ROBOT}/heartbeat", headers=auth())
    n = len(beats)
    assert wait_for(lambda: len(beats) > n, timeout=10)
    assert app.post(f"/v1/console/controller/{ROBOT}/heartbeat", json={"stop": True}, headers=auth()).json() \
        == {"ok": True, "lease_s": 0.0}
    assert wait_for(stopped, timeout=10)


def _update(task, revision):
    model = TaskModel(task=task, n_demos=revision, objects=[ObjectNode(name="cup", kind="object")], edges=[],
                      coordination=Coordination(strategy="uncoordinated_unimanual"))
    return TaskModelUpdate(model=model, revision=revision)


def test_revision_history_is_kept_and_survives_a_restart(app, make_bus, tmp_path):
    from bikvil_ingest.console.hub import Hub
    pub = make_bus("learner-standin")
    key = topics.TASK_MODEL.key(task="cups")
    assert wait_subscribed(pub, str(key), 10)
    for rev in (1, 2, 2, 1, 3):           # repeated and older revisions are not history
        pub.put(key, _update("cups", rev))
    assert wait_for(lambda: [r["revision"] for r in app.get("/v1/console/tasks/cups/revisions",
                                                            headers=auth()).json()] == [1, 2, 3], timeout=10)
    again = Hub(None, app.hub.s, tmp_path / "ingest")
    assert [r["revision"] for r in again.revisions("cups")] == [1, 2, 3]
    assert app.get("/v1/console/tasks/bad task/revisions", headers=auth()).status_code == 400


def test_graph_without_a_learner_and_bad_task(app):
    r = app.get("/v1/console/tasks/cups/graph.svg", headers=auth())
    assert r.status_code == 504 and "learner" in r.json()["message"]
    assert app.get("/v1/console/tasks/no%20way/graph.svg", headers=auth()).status_code == 400
