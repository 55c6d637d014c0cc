"""The learner service on a real router: demos in one by one, successive model updates with revisions and diffs,
queries for the latest, a bad demo reported, kill -9 and restart reloading the stored demos."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading

import pytest

from bikvil_proto.common import ErrorReply, Progress
from bikvil_proto.demo import DemoStatus
from bikvil_proto.model import TaskModelUpdate
from bikvil_shared import topics
from helpers import wait_for
from learner.h4_demos import make_demos

from bikvil_learner.service import LearnerCore
from bikvil_learner.store import DemoStore

TASK = "place_spoon"


def test_core_numbers_diffs_and_survives_restart(tmp_path):
    demos = make_demos(5)
    core = LearnerCore(DemoStore(tmp_path))
    assert core.start() == []
    revs = []
    for d in demos:
        assert core.add(d).status == "new"
        revs.append(core.relearn(TASK))
    assert [u.revision for u in revs] == [1, 2, 3, 4, 5]
    assert [u.model.n_demos for u in revs] == [1, 2, 3, 4, 5]
    assert revs[0].diff.edges_appeared                                  # everything appears at first
    assert any(u.diff.edges_vanished or u.diff.constraints_appeared for u in revs[1:])
    assert core.add(demos[0]).status == "duplicate"
    again = LearnerCore(DemoStore(tmp_path))                            # a restart
    assert again.start() == [TASK]
    assert again.latest(TASK).revision == 5
    up = again.relearn(TASK)                                            # same demos, same model:
    assert up is again.latest(TASK) and up.revision == 5               # no new revision
    again.store.reject(TASK, demos[4].demo, "test")                     # the model changes: the next number
    up = again.relearn(TASK)
    assert up.revision == 6 and up.model.n_demos == 4
    third = LearnerCore(DemoStore(tmp_path))
    third.start()
    assert third.latest(TASK).revision == 6 and third.relearn(TASK) is third.latest(TASK)


def test_core_reports_learner_errors(tmp_path):
    def broken(demos, progress=None):
        raise ValueError("demo demo00: points/spoon: 3 points, other demos have 300")
    core = LearnerCore(DemoStore(tmp_path), learn_fn=broken)
    core.add(make_demos(1)[0])
    with pytest.raises(ValueError, match="points/spoon"):
        core.relearn(TASK)
    assert core.latest(TASK) is None


_starts = itertools.count()


def _start(env):
    """The learner service as a process under a fresh instance name (``proc.instance``), so that waiting for its
    liveliness token never mistakes a killed predecessor's token, still held by the router, for it."""
    instance = f"learner-t{next(_starts)}"
    p = subprocess.Popen([sys.executable, "-m", "bikvil_learner"], env=dict(env, BIKVIL_INSTANCE=instance),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    p.instance = instance
    return p


def _wait_ready(bus, proc, task=TASK, timeout=30.0):
    """Until the service's liveliness token is seen (its subscribers and queryables are declared before it);
    then its answer to a query on the task's model key."""
    def up() -> bool:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        return ("learner", proc.instance) in bus.alive("learner", timeout=1.0)
    assert wait_for(up, timeout, interval=0.1), "learner service did not come up"
    return bus.request(topics.TASK_MODEL.key(task=task), None, None, timeout=5.0)


def test_service_end_to_end(bus_env, make_bus, tmp_path):
    bus = make_bus("test-learner")
    updates: list[TaskModelUpdate] = []
    statuses: list[DemoStatus] = []
    progress: list[Progress] = []
    lock = threading.Lock()

    def keep(lst):
        def cb(key, msg):
            with lock:
                lst.append(msg)
        return cb
    bus.subscribe(topics.TASK_MODEL.key(task=TASK), keep(updates), TaskModelUpdate)
    bus.subscribe(topics.DEMO_STATUS.all(task=TASK), keep(statuses))
    bus.subscribe(topics.PROGRESS.all(service="learner", task=TASK), keep(progress))
    demos = make_demos(6)
    proc = _start(bus_env)
    try:
        first = _wait_ready(bus, proc)
        assert isinstance(first, ErrorReply) and first.code == "not_found"
        for i, d in enumerate(demos[:3]):                 # one by one: one update each
            bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo=d.demo), d.to_message())
            assert wait_for(lambda: len(updates) == i + 1, 30), f"no update for demo {i}"
        assert [u.revision for u in updates] == [1, 2, 3]
        assert [u.model.n_demos for u in updates] == [1, 2, 3]
        assert "spoon->virtual_spoon" in updates[0].diff.edges_appeared    # 1 demo: a pose constraint only
        assert "spoon->plate" in updates[2].diff.edges_appeared            # 3 demos: p2p on the plate appear
        assert any(c.startswith("spoon->plate:p2p#") for c in updates[2].diff.constraints_appeared)
        latest = bus.request(topics.TASK_MODEL.key(task=TASK), None, TaskModelUpdate, timeout=5)
        assert latest.revision == 3 and latest.model.n_demos == 3
        assert wait_for(lambda: sum(s.stage == "learned" for s in statuses) == 3, 10)
        assert progress and {p.stage for p in progress} >= {"preprocess", "coordination"}

        # a bad demo (wrong point count) is reported and does not stop the service
        bad = make_demos(1, seed=9, n_points=10)[0]
        bad.demo = "bad"
        bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo="bad"), bad.to_message())
        assert wait_for(lambda: any(s.demo == "bad" and s.stage == "failed" for s in statuses), 30)
        msg = next(s.message for s in statuses if s.demo == "bad")
        assert "spoon" in msg or "points" in msg, msg
        # a message whose names disagree with its key is refused with a status naming both
        bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo="elsewhere"), demos[0].to_message())
        assert wait_for(lambda: any(s.demo == "elsewhere" and s.stage == "failed" for s in statuses), 10)
        assert "not place_spoon/elsewhere" in next(s.message for s in statuses if s.demo == "elsewhere")
        # the same content again under another name: stored once, no new revision
        dup = make_demos(1)[0]
        dup.demo = "copy"
        bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo="copy"), dup.to_message())
        assert wait_for(lambda: any(s.demo == "copy" for s in statuses), 10)
        assert "same content" in next(s.message for s in statuses if s.demo == "copy")

        os.kill(proc.pid, signal.SIGKILL)                 # kill -9, then restart: demos come back from disk
        proc.wait(10)
        stored = tmp_path / "data" / "learner" / TASK / "demos"
        assert sorted(p.name for p in stored.glob("*.npz")) == ["demo00.npz", "demo01.npz", "demo02.npz"]
        (stored / "demo02.npz").write_bytes(b"torn")  # a corrupt file: reported and skipped, never a crash
        n_before = len(updates)
        proc = _start(bus_env)
        assert wait_for(lambda: len(updates) > n_before, 40), "no update after restart"
        with lock:
            up = updates[-1]
        assert [u.revision for u in updates[n_before:]] == [4]    # the model changed: only the new revision
        assert up.model.n_demos == 2   # bad moved aside, the copy kept once, demo02 corrupt
        assert (tmp_path / "data" / "learner" / TASK / "rejected" / "bad.npz").exists()
        assert wait_for(lambda: any(s.demo == "demo02" and s.stage == "failed" and "skipped" in s.message
                                    for s in statuses), 10)
        for d in demos[2:]:                               # a burst: queued while learning, none lost
            bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo=d.demo), d.to_message())
        assert wait_for(lambda: updates[-1].model.n_demos == 6, 40)
        latest = bus.request(topics.TASK_MODEL.key(task=TASK), None, TaskModelUpdate, timeout=5)
        assert latest.revision == updates[-1].revision and latest.model.n_demos == 6
        assert sorted(latest.model.demos) == [d.demo for d in demos]
        assert wait_for(lambda: {s.demo for s in statuses if s.stage == "learned"} >= {d.demo for d in demos}, 10)
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_restart_reannounces_without_a_new_revision(bus_env, make_bus, tmp_path):
    """A learner restarted on unchanged demos re-announces its stored latest revision and publishes no new one:
    the next update after the restart is the next demo's."""
    bus = make_bus("test-learner-restart")
    updates: list[TaskModelUpdate] = []
    bus.subscribe(topics.TASK_MODEL.key(task=TASK), lambda k, m: updates.append(m), TaskModelUpdate)
    demos = make_demos(3)
    proc = _start(bus_env)
    try:
        _wait_ready(bus, proc)
        for i, d in enumerate(demos[:2]):
            bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo=d.demo), d.to_message())
            assert wait_for(lambda: len(updates) == i + 1, 30), f"no update for demo {i}"
        proc.terminate()
        assert proc.wait(15) == 0
        n_before = len(updates)
        proc = _start(bus_env)
        assert wait_for(lambda: len(updates) > n_before, 40), "no re-announcement after restart"
        again = updates[n_before]
        assert again.revision == 2 and again.model.n_demos == 2
        assert again.model.header.stamp == updates[1].model.header.stamp      # the stored update itself
        bus.put(topics.DEMO_TRAJECTORY.key(task=TASK, demo=demos[2].demo), demos[2].to_message())
        assert wait_for(lambda: updates[-1].model.n_demos == 3, 40), [u.revision for u in updates]
        assert [u.revision for u in updates[n_before:]] == [2, 3], "a restart on unchanged demos made a revision"
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
