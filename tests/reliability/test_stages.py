"""The demo state machine's rules (pure), ``bikvil up``'s restart backoff and the metrics' text format."""
from __future__ import annotations

from types import SimpleNamespace

from bikvil_proto import Ack, ErrorReply
from bikvil_cli.local import Backoff, status_line
from bikvil_ingest import stages
from bikvil_shared.metrics import Metrics, prometheus_text


def test_backoff_doubles_up_to_the_cap():
    p = stages.RetryPolicy(base_s=0.5, factor=2.0, cap_s=3.0, max_attempts=5)
    assert [p.backoff(n) for n in range(1, 6)] == [0.5, 1.0, 2.0, 3.0, 3.0]


def test_classify_ok_transient_permanent():
    assert stages.classify(Ack(detail={"stored": "new"})).kind == "ok"
    assert stages.classify(Ack(detail={"stored": "new"})).detail == {"stored": "new"}
    assert stages.classify(ErrorReply(code="refused", message="NaN in points/cup")).kind == "permanent"
    assert stages.classify(ErrorReply(code="bad_request", message="x")).kind == "permanent"
    assert stages.classify(ErrorReply(code="internal", message="disk full")).kind == "transient"
    t = stages.classify(error=TimeoutError("no reply"))
    assert t.kind == "transient" and "timeout" in t.reason
    assert stages.classify(Ack(ok=False)).kind == "transient"


def test_after_failure_retries_then_gives_up_and_explains():
    p = stages.RetryPolicy(base_s=1.0, factor=2.0, cap_s=10.0, max_attempts=3)
    wait, msg = stages.after_failure("learner", 1, stages.classify(error=TimeoutError("no reply")), p)
    assert wait == 1.0 and "transient" in msg and "retry 2 of 3" in msg
    wait, msg = stages.after_failure("learner", 3, stages.classify(error=TimeoutError("no reply")), p)
    assert wait is None and "gave up after 3 attempts" in msg
    wait, msg = stages.after_failure("learner", 1, stages.classify(ErrorReply(code="refused", message="bad")), p)
    assert wait is None and "permanent, not retried" in msg and "bad" in msg


def test_due_demos_only_in_hand_over_stages():
    recs = [SimpleNamespace(id="a", stage="trajectory", due=5.0), SimpleNamespace(id="b", stage="tracking", due=20.0),
            SimpleNamespace(id="c", stage="learned", due=1.0), SimpleNamespace(id="d", stage="accepted", due=0.0),
            SimpleNamespace(id="e", stage="handpose", due=9.0)]
    assert stages.due_demos(recs, 10.0) == ["a", "e"]


def test_restart_backoff_of_bikvil_up():
    b = Backoff(base_s=1.0, cap_s=4.0, reset_s=60.0)
    assert b.died("learner", 0.0) == 1.0
    assert b.died("learner", 0.2) is None                 # the same death is reported once
    assert not b.ready("learner", 0.5) and b.ready("learner", 1.0)
    assert b.died("learner", 2.0) == 2.0                  # died again soon: the backoff doubles
    assert b.ready("learner", 4.0)
    assert b.died("learner", 5.0) == 4.0 and b.ready("learner", 9.0)
    assert b.died("learner", 9.5) == 4.0                  # capped
    assert b.ready("learner", 13.5)
    assert b.died("learner", 200.0) == 1.0                # stayed up past reset_s: back to the base


def test_metrics_counts_latencies_and_prometheus_text():
    m = Metrics("ingest", "ingest-1", bus=SimpleNamespace(rejected={"bikvil/x": 2}))
    m.count("retries", stage="learner")
    m.count("retries", stage="learner")
    m.count("failures")
    m.observe("learner_handover", 0.25)
    m.observe("learner_handover", 0.75)
    st = m.status()
    assert st.counts["retries"] == 2 and st.counts["retries.learner"] == 2 and st.counts["failures"] == 1
    assert st.counts["rejected"] == 2
    assert st.latency_s["learner_handover"] == {"count": 2.0, "sum": 1.0, "max": 0.75}
    text = prometheus_text([st])
    assert "# TYPE bikvil_retries_total counter" in text
    assert 'bikvil_retries_total{service="ingest",instance="ingest-1",stage="learner"} 2' in text
    assert 'bikvil_rejected_total{service="ingest",instance="ingest-1"} 2' in text
    assert 'bikvil_stage_seconds_count{service="ingest",instance="ingest-1",stage="learner_handover"} 2' in text
    assert 'bikvil_stage_seconds_sum{service="ingest",instance="ingest-1",stage="learner_handover"} 1.000000' in text
    line = status_line(st)
    assert line.startswith("rejected 2 retries 2 failures 1") and "learner_handover 0.50 s (2)" in line


def test_metrics_never_negative():
    m = Metrics("x", "x-1")
    m.observe("s", -1.0)
    assert m.status().latency_s["s"]["sum"] == 0.0


def test_local_stack_restarts_a_killed_router(tmp_path):
    """``bikvil up``'s loop: a SIGKILLed process is started again after its backoff, and it says so."""
    import os
    import signal
    import time

    from bikvil_cli.local import LocalStack
    from helpers import free_port, wait_for, wait_port

    stack = LocalStack(free_port(), services=[], log_dir=tmp_path / "logs", env=dict(os.environ)).start()
    try:
        first = stack.procs["router"]
        os.kill(first.pid, signal.SIGKILL)
        first.wait(10)
        said: list[str] = []
        b = Backoff(base_s=0.1)
        assert wait_for(lambda: said.extend(stack.restart_dead(time.monotonic(), b)) or
                        stack.procs["router"] is not first, timeout=10)
        assert any("router exited with code -9" in s and "restarting it in 0.1 s" in s for s in said), said
        assert any("router restarted (restart 1)" in s for s in said), said
        wait_port(stack.port, 30)
    finally:
        stack.stop()
