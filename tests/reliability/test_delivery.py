"""Delivery guarantee on the real bus: liveliness after the entities, ingest's acknowledged hand-over with
retries, persisted attempts, permanent failures explained, resumption after a restart, reconciliation, the status
query and ``GET /metrics``."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from bikvil_proto import Ack, ErrorReply
from bikvil_proto.common import ServiceStatus
from bikvil_proto.demo import DemoInventory, DemoTrajectory
from bikvil_shared import topics, trajectory
from helpers import wait_for, wait_queryable


def traj_bytes(task: str, seed: int, T: int = 5) -> bytes:
    rng = np.random.default_rng(seed)
    d = trajectory.Demo(task=task, demo=f"t{seed}", time=np.arange(T) / 10.0,
                        points={"cup": rng.normal(0, 0.1, (T, 6, 3)).astype(np.float32)},
                        hands={"left_hand": rng.normal(0, 0.1, (T, 21, 3)).astype(np.float32)},
                        categories={"cup": "cup"})
    return trajectory.to_bytes(d)


class ScriptedLearner:
    """A real queryable on the learner's hand-over key answering from a script (then Ack for ever)."""

    def __init__(self, bus, task: str, script: list):
        self.calls, self.script, self.lock = [], list(script), threading.Lock()
        bus.queryable(topics.LEARNER_DEMO.all(task=task), self.answer)

    def reached(self, asker, task: str) -> bool:
        """Whether ``asker``'s session knows this queryable (a hand-over put before would find no learner)."""
        return wait_queryable(asker, str(topics.LEARNER_DEMO.key(task=task, demo="probe")))

    def answer(self, key, msg):
        with self.lock:
            self.calls.append(msg)
            return self.script.pop(0) if self.script else Ack(detail={"stored": "new", "in_model": False})


def make_ingest(tmp_path, bus, **kw):
    from bikvil_ingest.service import IngestService
    from bikvil_ingest.settings import IngestSettings

    s = IngestSettings(host="127.0.0.1", data_root=tmp_path / "data", retry_base_s=0.05, retry_cap_s=0.2,
                       retry_tick_s=0.05, **kw)
    svc = IngestService(s, bus)
    svc.start()
    return svc


def test_transient_failure_retried_with_persisted_attempts_then_resumed_after_restart(tmp_path, make_bus):
    task = "rel_transient"
    ing_bus, learner_bus = make_bus("ingest"), make_bus("learner-test")
    fake = ScriptedLearner(learner_bus, task, [ErrorReply(code="internal", message="disk busy")] * 2)
    assert fake.reached(ing_bus, task)
    svc = make_ingest(tmp_path, ing_bus)
    try:
        rec, _ = svc.upload(task, "a.npz", traj_bytes(task, 1), None)
        assert wait_for(lambda: len(fake.calls) >= 3, 30), svc.store.get(rec.id).messages
        assert wait_for(lambda: "learner stored" in svc.store.get(rec.id).messages[-1], 10)
        r = svc.store.get(rec.id)
        assert r.attempts["learner"] == 3 and r.stage == "trajectory"
        assert any("attempt 1 failed (transient: internal: disk busy)" in m for m in r.messages), r.messages
        assert svc.metrics.status().counts["retries.learner"] == 2
        assert isinstance(fake.calls[0], DemoTrajectory) and fake.calls[0].demo == rec.id
    finally:
        svc.stop()
    # a restart of ingest: the attempt count is on disk and the demo (still not in a model) is handed over again
    svc2 = make_ingest(tmp_path, ing_bus, learn_deadline_s=0.2)
    try:
        assert svc2.store.get(rec.id).attempts["learner"] >= 3
        n = len(fake.calls)
        assert wait_for(lambda: len(fake.calls) > n, 20), "not resumed after the restart"
    finally:
        svc2.stop()


def test_permanent_refusal_fails_the_demo_with_the_reason(tmp_path, make_bus):
    task = "rel_permanent"
    ing_bus, learner_bus = make_bus("ingest"), make_bus("learner-test")
    fake = ScriptedLearner(learner_bus, task, [ErrorReply(code="refused", message="points/cup: NaN at step 3")])
    assert fake.reached(ing_bus, task)
    svc = make_ingest(tmp_path, ing_bus)
    try:
        rec, _ = svc.upload(task, "b.npz", traj_bytes(task, 2), None)
        assert wait_for(lambda: svc.store.get(rec.id).stage == "failed", 20), svc.store.get(rec.id).messages
        msg = svc.store.get(rec.id).messages[-1]
        assert "permanent, not retried" in msg and "NaN at step 3" in msg
        assert len(fake.calls) == 1 and svc.metrics.status().counts["failures"] == 1
    finally:
        svc.stop()


def test_no_learner_then_one_appears_and_reconciliation(tmp_path, make_bus):
    task = "rel_late"
    ing_bus = make_bus("ingest")
    svc = make_ingest(tmp_path, ing_bus, max_attempts=1000)
    try:
        rec, _ = svc.upload(task, "c.npz", traj_bytes(task, 3), None)
        assert wait_for(lambda: svc.store.get(rec.id).attempts.get("learner", 0) >= 2, 20)
        assert any("transient" in m for m in svc.store.get(rec.id).messages)
        learner_bus = make_bus("learner-test")
        fake = ScriptedLearner(learner_bus, task, [])
        assert wait_for(lambda: fake.calls, 20), "the hand-over was not retried once a learner answered"
        # reconciliation: a learner holding nothing gets the demo again; one holding it gets nothing
        rep = learner_bus.request(topics.INGEST_RECONCILE, DemoInventory(have={task: [rec.id]}))
        assert isinstance(rep, Ack) and rec.id not in rep.detail["resent"]
        n = len(fake.calls)
        rep = learner_bus.request(topics.INGEST_RECONCILE, DemoInventory(have={}))
        assert rec.id in rep.detail["resent"]
        assert wait_for(lambda: len(fake.calls) > n, 20)
        bad = learner_bus.request(topics.INGEST_RECONCILE, None)
        assert isinstance(bad, ErrorReply) and "DemoInventory" in bad.message
    finally:
        svc.stop()


def test_status_query_answers_counts(make_bus):
    bus, asker = make_bus("rel-status"), make_bus("rel-asker", announce=False)
    bus.metrics.count("retries", stage="perception")
    bus.metrics.serve(bus)
    key = topics.SERVICE_STATUS.key(component="rel-status", instance=bus.instance)
    assert wait_queryable(asker, str(key))
    st = asker.request(key, None)
    assert isinstance(st, ServiceStatus) and st.counts["retries.perception"] == 1 and st.instance == bus.instance


SERVICE = """
import sys, time
from bikvil_shared import service, topics
def start(bus):
    time.sleep(1.0)   # the subject: a deliberately slow set-up (the token must not appear before the subscriber)
    bus.subscribe(topics.DEMO_STATUS.all(task="rel_alive"), lambda k, m: None)
    bus.queryable(topics.LEARNER_DEMO.all(task="rel_alive"), lambda k, m: None)
sys.exit(service.run("relalive", start))
"""


@pytest.mark.timeout(120)
def test_liveliness_only_after_subscribers_and_queryables(bus_env, make_bus):
    """The moment the token is seen, a publisher and a querier of the service's keys already match."""
    watch = make_bus("rel-watch", announce=False)
    pub = watch.session.declare_publisher(str(topics.DEMO_STATUS.key(task="rel_alive", demo="d")))
    q = watch.session.declare_querier(str(topics.LEARNER_DEMO.key(task="rel_alive", demo="d")))
    seen: list[tuple[bool, bool]] = []

    def on_alive(service, instance, alive):
        if service == "relalive" and alive:
            seen.append((pub.matching_status.matching, q.matching_status.matching))

    watch.watch_alive(on_alive, history=True)
    p = subprocess.Popen([sys.executable, "-c", SERVICE], env=dict(bus_env, BIKVIL_LOG_LEVEL="WARNING"))
    try:
        assert wait_for(lambda: seen, 60), "the service never announced itself"
        assert seen[0] == (True, True), f"token before the subscriber/queryable matched: {seen[0]}"
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(20)
        pub.undeclare()
        q.undeclare()


def test_bikvil_status_shows_counts(router, make_bus):
    """``bikvil status`` lists a live service with its counters and latencies (from its status queryable)."""
    import typer
    from typer.testing import CliRunner

    from bikvil_cli import local

    svc = make_bus("relstat", announce=False)
    svc.metrics.count("retries", 3, stage="learner")
    svc.metrics.observe("learner_handover", 0.5)
    svc.metrics.serve(svc)
    svc.announce()
    app = typer.Typer()
    app.callback()(lambda: None)
    local.register(app)
    out = ""
    for _ in range(20):   # until the fresh client sees the token and the queryable
        r = CliRunner().invoke(app, ["status", "--connect", router, "--timeout", "1"])
        out = r.output
        if "relstat" in out and "retries 3" in out:
            break
    line = next((x for x in out.splitlines() if x.startswith("relstat")), "")
    assert "rejected 0 retries 3 failures 0" in line and "learner_handover 0.50 s (1)" in line, out
