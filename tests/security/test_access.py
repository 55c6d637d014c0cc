"""The access rules on a real TLS router, with a real ingest process: who may put, subscribe and query what, and
the attacks of issue 13 (a path in a model's task, a forged revision, a forged failure) refused and logged."""
from __future__ import annotations

import httpx
import numpy as np
import pytest
from sec_helpers import ROOT, start_ingest, tls_env
from helpers import wait_for, wait_queryable, wait_subscribed

from bikvil_proto import Ack, Header
from bikvil_proto.controller import Command, Heartbeat
from bikvil_proto.demo import DemoStatus, DemoUpload
from bikvil_proto.model import Coordination, TaskModel, TaskModelUpdate
from bikvil_shared import access, topics, trajectory

TOKEN = "test-token-security"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _model(task: str, revision: int, source: str = "learner-1", demos=("d0",)) -> TaskModelUpdate:
    m = TaskModel(task=task, n_demos=len(demos), objects=[], edges=[],
                  coordination=Coordination(strategy="uncoordinated_unimanual"), demos=list(demos))
    return TaskModelUpdate(model=m, revision=revision, header=Header(source=source))


def _traj(task: str, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    d = trajectory.Demo(task=task, demo=f"t{seed}", time=np.arange(5) / 10.0,
                        points={"cup": rng.normal(0, 0.1, (5, 6, 3)).astype(np.float32)},
                        hands={"left_hand": rng.normal(0, 0.1, (5, 21, 3)).astype(np.float32)},
                        categories={"cup": "cup"})
    return trajectory.to_bytes(d)


def test_rules_file_is_generated_from_the_registry():
    """deploy/zenoh/access.json5 is exactly what the generator makes of topics.py: no drift."""
    text = (ROOT / "deploy" / "zenoh" / "access.json5").read_text()
    assert text == access.render(), "regenerate: python -m bikvil_shared.access > deploy/zenoh/access.json5"
    ac = access.parse_rules_file(text)
    assert ac["default_permission"] == "deny"
    rules = {r["id"]: r for r in ac["rules"]}
    assert rules["learner:put:ingress:put"]["key_exprs"].count("bikvil/task/*/model") == 1
    puts_model = [r["id"].split(":")[0] for r in ac["rules"] if r["flows"] == ["ingress"] and "put" in r["messages"]
                  and "bikvil/task/*/model" in r["key_exprs"]]
    assert puts_model == ["learner"]
    assert "bikvil/controller/*/cmd/operator" in rules["operator:query:ingress:query"]["key_exprs"]
    assert "bikvil/progress/tracking/*/*" in rules["tracking:put:ingress:put"]["key_exprs"]


def test_every_topic_needs_a_decision(monkeypatch):
    monkeypatch.setitem(topics.TOPICS, "NEW_THING", topics.Topic("bikvil/new/{task}", TaskModelUpdate, "new"))
    with pytest.raises(ValueError, match="NEW_THING"):
        access.rules()


@pytest.fixture
def secure_ingest(secure_router, certs, procs, tmp_path):
    env = tls_env(certs, "ingest", secure_router)
    proc, url = start_ingest(procs, env, tmp_path / "data", tmp_path / "ingest.log", BIKVIL_INGEST_TOKEN=TOKEN)
    return proc, url, tmp_path / "data"


def _model_rev(url: str, task: str):
    r = httpx.get(f"{url}/v1/tasks/{task}/model", headers=AUTH, timeout=10)
    return r.json()["revision"] if r.status_code == 200 else None


def test_only_the_learner_puts_models(role_bus, secure_ingest):
    proc, url, data = secure_ingest
    viewer, tracking, learner = role_bus.open("viewer"), role_bus.open("tracking"), role_bus.open("learner")
    key = topics.TASK_MODEL.key(task="t1")
    watcher = role_bus.open("operator")
    seen = []
    watcher.subscribe(key, lambda k, m: seen.append((m.revision, m.header.source)))
    for b in (viewer, tracking, learner):
        assert wait_subscribed(b, str(key))
    viewer.put(key, _model("t1", 1, source="learner-viewer"))
    tracking.put(key, _model("t1", 1, source="learner-tracking"))
    learner.put(key, _model("t1", 1, source="learner-real"))
    assert wait_for(lambda: _model_rev(url, "t1") == 1, 15)
    assert wait_for(lambda: (1, "learner-real") in seen, 5)
    assert seen == [(1, "learner-real")]                     # the others never left their session
    assert [p.name for p in (data / "ingest" / "models").iterdir()] == ["t1.msgpack"]
    assert httpx.get(f"{url}/v1/tasks/t1/model", headers=AUTH).json()["header"]["source"] == "learner-real"


def test_model_attacks_refused_and_logged(role_bus, secure_ingest, tmp_path):
    proc, url, data = secure_ingest
    learner = role_bus.open("learner")
    key = topics.TASK_MODEL.key(task="t1")
    assert wait_subscribed(learner, str(key))
    # a path as task (the key is t1's): refused where it enters (the message's names are checked on decode)
    learner.put(key, _model("../../outside/pwned", 1))
    # another task than the key's, a forged far-ahead revision, a model sent by someone else than the learner
    learner.put(key, _model("t2", 1))
    learner.put(key, _model("t1", 1 << 40))
    learner.put(key, _model("t1", 1, source="tracking-1"))
    assert wait_for(lambda: proc.text().count("refused a model update") >= 3, 15), proc.text()[-2000:]
    log = proc.text()
    assert "rejected message on bikvil/task/t1/model" in log and "$.model.task" in log
    assert "published on the key of task 't1'" in log and "beyond the largest accepted step" in log
    assert "not by the learner" in log
    assert not list(tmp_path.rglob("pwned*")) and not (data / "outside").exists()
    assert _model_rev(url, "t1") is None
    # the real revisions are kept, each following the last; an old one does not replace a newer one
    learner.put(key, _model("t1", 1))
    assert wait_for(lambda: _model_rev(url, "t1") == 1, 15)
    learner.put(key, _model("t1", 2))
    assert wait_for(lambda: _model_rev(url, "t1") == 2, 15)
    learner.put(key, _model("t1", (1 << 40)))
    learner.put(key, _model("t1", 1))
    assert wait_for(lambda: proc.text().count("refused a model update") >= 5, 15)
    assert _model_rev(url, "t1") == 2


def test_forged_failures_refused(role_bus, secure_ingest):
    proc, url, data = secure_ingest
    r = httpx.post(f"{url}/v1/demos", data={"task": "pour"}, files={"file": ("t.npz", _traj("pour", 1))},
                   headers=AUTH, timeout=30)
    assert r.status_code == 201, r.text
    demo = r.json()["id"]
    stage = lambda: httpx.get(f"{url}/v1/demos/{demo}", headers=AUTH).json()["stage"]  # noqa: E731
    assert wait_for(lambda: stage() == "trajectory", 15)
    key = topics.DEMO_STATUS.key(task="pour", demo=demo)
    viewer, operator, tracking = role_bus.open("viewer"), role_bus.open("operator"), role_bus.open("tracking")
    for b in (viewer, operator, tracking):
        assert wait_subscribed(b, str(key))
    # the access rules drop it: viewer and operator may not put demo status at all
    viewer.put(key, DemoStatus.failure("pour", demo, "learner", "forged by viewer", source="learner-1"))
    operator.put(key, DemoStatus.failure("pour", demo, "learner", "forged by operator", source="learner-1"))
    # tracking may put status, but the demo is at the learner's stage: ingest refuses and logs it
    tracking.put(key, DemoStatus.failure("pour", demo, "tracking", "forged by tracking", source="tracking-1"))
    assert wait_for(lambda: "refused a failure of demo" in proc.text(), 15), proc.text()[-2000:]
    assert "'tracking' does not own the demo's stage 'trajectory'" in proc.text()
    assert "forged by viewer" not in proc.text() and "forged by operator" not in proc.text()
    assert stage() == "trajectory"
    # the learner, which owns the stage, can fail it
    learner = role_bus.open("learner")
    assert wait_subscribed(learner, str(key))
    learner.put(key, DemoStatus.failure("pour", demo, "learner", "no usable frames", source="learner-1"))
    assert wait_for(lambda: stage() == "failed", 15)
    msgs = httpx.get(f"{url}/v1/demos/{demo}", headers=AUTH).json()["messages"]
    assert "no usable frames" in msgs[-1] and not any("forged" in m for m in msgs)


def test_controller_commands_and_heartbeats_only_from_operators_under_their_name(role_bus):
    controller = role_bus.open("controller", service="controller")
    cmds, beats = [], []
    controller.queryable(topics.CONTROLLER_CMD.all(robot="armar6"),
                         lambda k, c: (cmds.append((topics.CONTROLLER_CMD.parse(k)["operator"], c.op)), Ack())[1])
    controller.subscribe(topics.CONTROLLER_HEARTBEAT.all(robot="armar6"),
                         lambda k, h: beats.append(topics.CONTROLLER_HEARTBEAT.parse(k)["operator"]))
    op, alice, viewer = role_bus.open("operator"), role_bus.open("operator-alice"), role_bus.open("viewer")
    key = lambda who: topics.CONTROLLER_CMD.key(robot="armar6", operator=who)  # noqa: E731
    assert wait_queryable(op, str(key("operator")))
    assert isinstance(op.request(key("operator"), Command(op="estop"), timeout=5), Ack)
    assert isinstance(alice.request(key("operator-alice"), Command(op="estop"),
                                    timeout=5), Ack)
    for who, b, name in ((("alice as operator"), alice, "operator"), ("viewer", viewer, "viewer"),
                         ("viewer as operator", viewer, "operator")):
        with pytest.raises(TimeoutError):
            b.request(key(name), Command(op="start"), timeout=1.5)
    assert cmds == [("operator", "estop"), ("operator-alice", "estop")]
    hb = lambda who: topics.CONTROLLER_HEARTBEAT.key(robot="armar6", operator=who)  # noqa: E731
    assert wait_subscribed(op, str(hb("operator")))
    viewer.put(hb("operator"), Heartbeat())
    alice.put(hb("operator"), Heartbeat())
    op.put(hb("operator"), Heartbeat())
    assert wait_for(lambda: beats == ["operator"], 5) and beats == ["operator"]


def test_viewer_reads_the_model_only(role_bus):
    learner, viewer = role_bus.open("learner", service="learner"), role_bus.open("viewer")
    learner.queryable(topics.TASK_MODEL.all(), lambda k, q: _model("t9", 4))
    got, frames = [], []
    viewer.subscribe(topics.TASK_MODEL.all(), lambda k, m: got.append(m.revision))
    viewer.subscribe_raw(topics.DEMO_FRAMES.all(), lambda s: frames.append(s))
    assert wait_queryable(viewer, "bikvil/task/t9/model")
    assert viewer.request(topics.TASK_MODEL.key(task="t9"), timeout=5).revision == 4
    ingest, operator = role_bus.open("ingest"), role_bus.open("operator")
    control = []   # the operator reads everything: when its copy arrived, the viewer's would have too
    operator.subscribe_raw(topics.DEMO_FRAMES.all(), lambda s: control.append(s))
    assert wait_subscribed(ingest, "bikvil/demo/t9/d/frames")
    learner.put(topics.TASK_MODEL.key(task="t9"), _model("t9", 5))
    ingest.put(topics.DEMO_FRAMES.key(task="t9", demo="d"), b"frames")
    assert wait_for(lambda: got == [5] and control, 5)
    assert frames == []


def test_uploads_over_zenoh_only_from_operators(role_bus, secure_ingest):
    proc, url, data = secure_ingest
    operator, viewer = role_bus.open("operator"), role_bus.open("viewer")
    assert wait_queryable(operator, str(topics.INGEST_UPLOAD.key()))
    up = DemoUpload(task="pour", filename="t.npz", data=_traj("pour", 7), token=TOKEN)
    with pytest.raises(TimeoutError):
        viewer.request(topics.INGEST_UPLOAD.key(), up, timeout=1.5)
    rep = operator.request(topics.INGEST_UPLOAD.key(), up, timeout=10)
    assert isinstance(rep, Ack) and rep.detail["duplicate"] is False
    ids = [d["id"] for t in httpx.get(f"{url}/v1/tasks", headers=AUTH).json() for d in t["demos"]]
    assert ids == [rep.detail["demo"]]                 # one demo: the viewer's never arrived
