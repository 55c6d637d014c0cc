"""Faults with plain processes on loopback (no Docker): the router restarted, and the fault matrix: SIGKILL of
ingest, tracking, handpose, the learner or the router at seeded moments of an upload, each restarted.

The router-restart test measures how long Bus sessions (clients and peers) need after the router comes
back until publish/subscribe works again; the deployment promise is < 5 s. The kit is tests/fault_kit.py.
"""
from __future__ import annotations

import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from fault_kit import (FAST_RETRY, MATRIX_BUNDLES, PIPELINE, RECONNECT_LIMIT_S, TASK, TINY_DEMOS, Job, Uploader,
                       demo_ids, kill_restart, learned_once, model_differs, stage_of, stop_proc, synth, tiny_bundles,
                       watch_statuses)
from helpers import free_port, start_router, wait_for, wait_subscribed

from bikvil_proto import Progress
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig

pytestmark = pytest.mark.heavy   # minutes of processes: early, beside the rest (make test's two workers)


def _pubsub_recovers(pub: Bus, sub_got: list, key: str, limit: float) -> float:
    """Publish a fresh message every 50 ms until the subscriber has one; seconds taken (inf if never)."""
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < limit + 5.0:
        n += 1
        pub.put(key, Progress(job="after", stage="restart", done=n, total=0))
        if any(m.job == "after" for m in sub_got):
            return time.monotonic() - t0
        time.sleep(0.05)   # the 50 ms publish interval of this measurement (not a synchronisation)
    return float("inf")


@pytest.mark.parametrize("mode", ["client", "peer"])
@pytest.mark.timeout(60)
def test_router_restart_services_reconnect(mode):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = start_router(port)
    a = b = None
    try:
        a = Bus("fault-a", BusConfig(mode=mode, connect=[endpoint]))
        b = Bus("fault-b", BusConfig(mode=mode, connect=[endpoint]))
        got: list[Progress] = []
        key = "bikvil/test/faults/restart"
        b.subscribe(key, lambda k, m: got.append(m), Progress)
        assert wait_subscribed(a, key)
        a.put(key, Progress(job="before", stage="s", done=1, total=1))
        assert wait_for(lambda: got, timeout=5), "pub/sub does not work before the restart"

        router.send_signal(signal.SIGKILL)             # the harshest router failure
        router.wait(10)
        time.sleep(1.0)   # the subject: the router stays down for a second (the sessions notice the loss)
        router = start_router(port)                    # returns once the port listens again
        t_back = time.monotonic()
        took = _pubsub_recovers(a, got, key, RECONNECT_LIMIT_S)
        # peers may also talk directly; what proves they rejoined the router is a fresh client of the
        # new router seeing both liveliness tokens (which is also what the health checks look at)
        probe = Bus("fault-probe", BusConfig(mode="client", connect=[endpoint]), announce=False)
        try:
            seen = wait_for(lambda: {"fault-a", "fault-b"} <= {s for s, _ in probe.alive(timeout=0.5)},
                            timeout=RECONNECT_LIMIT_S + 5, interval=0.05)
        finally:
            probe.close()
        rejoined = time.monotonic() - t_back
        print(f"router restart ({mode}): pub/sub again after {took:.2f} s, both rejoined the router "
              f"after {rejoined:.2f} s")
        assert took < RECONNECT_LIMIT_S, f"{mode} pub/sub needed {took:.1f} s after the router came back"
        assert seen and rejoined < RECONNECT_LIMIT_S, \
            f"{mode} sessions rejoined the router after {rejoined:.1f} s (limit {RECONNECT_LIMIT_S} s)"
    finally:
        for bus in (a, b):
            if bus is not None:
                bus.close()
        stop_proc(router)


# ---- kill -9 of the learner mid-job, more uploads while it is down -------------------------------------------------
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_kill9_learner_mid_job_loses_no_demo(tmp_path):
    """Trajectories straight to the learner; the learner dies while learning, more demos are accepted while it
    is down (ingest has them), then it is restarted: every demo must end up in the model."""
    files = synth(tmp_path / "synth", 6)
    job = Job(tmp_path, ["ingest", "learner"])
    try:
        job.upload(files[:3])
        job.kill_mid_job("learner", timeout=120)
        job.upload(files[3:])
        job.procs.start("learner")
        job.assert_complete(len(files), timeout=120)
    finally:
        job.close()


# ---- the fault matrix: SIGKILL at seeded moments of a six-demo upload, for every pipeline process ------------------
# A "moment" is the n-th DemoStatus (trajectories) or the n-th Progress message of the victim (bundles) seen on the
# bus, n drawn from a seeded generator: reproducible without fixed sleeps. After each kill the process is started
# again. Disk full during an upload is tests/security/test_enospc.py (507, nothing kept, a retry accepted as new).
MATRIX_DEMOS = 6


def _reference_model(files, ids):
    """The fault-free model: the learner's own learn() on the same trajectories as the service gets them."""
    from bikvil_learner.learn import learn
    from bikvil_learner.settings import Settings
    from bikvil_shared import trajectory
    from bikvil_shared.trajectory import Demo

    demos = []
    for f, i in zip(files, ids):
        d = trajectory.load(f.read_bytes(), where=f.name)
        d.task, d.demo = TASK, i
        demos.append(Demo.from_message(d.to_message()))
    return learn(sorted(demos, key=lambda d: d.demo), Settings.load())


def run_matrix(tmp_path, victim: str, n_kills: int, seed: int) -> None:
    """Six trajectory uploads; SIGKILL ``victim`` at ``n_kills`` seeded moments (the n-th DemoStatus on the bus)."""
    files = synth(tmp_path / "synth", MATRIX_DEMOS)
    job = Job(tmp_path, ["ingest", "learner"], env=FAST_RETRY)
    rng = random.Random(seed)
    moments = sorted(rng.sample(range(1, 4 * len(files)), n_kills))   # about 4 DemoStatus per demo
    seen = watch_statuses(job)
    up = Uploader(job.url, files)
    try:
        up.start()
        for m in moments:
            wait_for(lambda: len(seen) >= m or (not up.is_alive() and len(up.ids) == len(files)
                                                and all(stage_of(job.url, i) == "learned" for i in up.ids)),
                     timeout=300, interval=0.05)
            kill_restart(job, victim)
        up.join(300)
        assert up.error is None and len(up.ids) == len(files), f"uploads: {up.error} {up.ids}"
        job.ids = up.ids
        model = learned_once(job, files, tmp_path, ingest_latencies=victim != "ingest")
        from bikvil_learner.service import same_model
        assert same_model(model, _reference_model(files, demo_ids(files))), \
            f"the model after {victim} kills differs from the fault-free model"
    finally:
        job.close()


#: the fast tier: one seeded kill per process
@pytest.mark.timeout(900)
@pytest.mark.parametrize("victim", ["ingest", "learner", "router"])
def test_fault_one_kill_trajectories(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=1, seed=14)


#: the full tier: five seeded moments per process
@pytest.mark.slow
@pytest.mark.timeout(2400)
@pytest.mark.parametrize("victim", ["ingest", "learner", "router"])
def test_fault_matrix_trajectories(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=5, seed=1400)


# ---- the perception cases: tiny rendered bundles through ingest, tracking, handpose and the learner -------------
#: bundle runs: fast retries, and clusters from 30 px (the default 60 px, meant for 640 px wide views, loses the
#: spoon at 160x120)
TINY_ENV = {**FAST_RETRY, "BIKVIL_TRACKING_MIN_CLUSTER_PIXELS": "30"}


@dataclass
class Reference:
    """The fault-free run of some bundles through the same services: its model, and the Progress messages each
    service published (the range the kill moments are drawn from)."""

    files: list[Path]
    env: dict[str, str]
    model: object
    progress: dict[str, int]


def _reference(tmp: Path, demos: tuple[int, ...]) -> Reference:
    """Render the tiny bundles of demos ``demos`` (indices) and learn them through the pipeline (TINY_ENV) without
    faults, every demo learned exactly once."""
    files = tiny_bundles(tmp / "bundles", demos)
    env = TINY_ENV
    job = Job(tmp, PIPELINE, env=env)
    seen = watch_statuses(job)
    try:
        t0 = time.monotonic()
        job.upload(files)
        model = learned_once(job, files, tmp, seen)
        print(f"fault-free run of the tiny bundles of demos {demos}: {time.monotonic() - t0:.0f} s, progress "
              f"messages { {s: len(job.progress[s]) for s in PIPELINE} }")
        return Reference(files, env, model, {s: len(job.progress[s]) for s in PIPELINE})
    finally:
        job.close()


@pytest.fixture(scope="module")
def tiny_ref(tmp_path_factory) -> Reference:
    return _reference(tmp_path_factory.mktemp("tiny-ref"), TINY_DEMOS)


@pytest.fixture(scope="module")
def matrix_ref(tmp_path_factory) -> Reference:
    return _reference(tmp_path_factory.mktemp("matrix-ref"), MATRIX_BUNDLES)


def spread_moments(seed: int, total: int, n: int) -> list[int]:
    """``n`` seeded kill moments in 1..total-1, one drawn in each of ``n`` equal parts of that range: random, yet
    spread over the whole upload (n=1: one draw over the whole range)."""
    rng = random.Random(seed)
    edges = [1 + k * (total - 1) // n for k in range(n + 1)]
    assert all(a < b for a, b in zip(edges, edges[1:])), f"{n} moments do not fit in {total - 1} messages"
    return [rng.sample(range(a, b), 1)[0] for a, b in zip(edges, edges[1:])]


def run_bundles(tmp_path, ref: Reference, victim: str, n_kills: int, seed: int) -> None:
    """Upload ``ref``'s bundles; SIGKILL ``victim`` at ``n_kills`` seeded moments spread over the upload, each the
    n-th Progress message of the victim (n below the fault-free run's count: every kill falls while it works on a
    demo), restart it: every demo learned exactly once and the model equal to the fault-free one (the pipeline is
    deterministic)."""
    job = Job(tmp_path, PIPELINE, env=ref.env)
    moments = spread_moments(seed, ref.progress[victim], n_kills)
    seen = watch_statuses(job)
    up = Uploader(job.url, ref.files)
    try:
        up.start()
        for m in moments:
            assert wait_for(lambda: len(job.progress[victim]) >= m, timeout=600, interval=0.05), \
                f"{victim} published {len(job.progress[victim])} Progress messages, the kill was due at {m}"
            kill_restart(job, victim)
        up.join(300)
        assert up.error is None and len(up.ids) == len(ref.files), f"uploads: {up.error} {up.ids}"
        job.ids = up.ids
        model = learned_once(job, ref.files, tmp_path, seen)
        from bikvil_learner.service import same_model
        assert same_model(model, ref.model), \
            f"the model after {victim} kills at {moments} differs from the fault-free one in " \
            f"{model_differs(model, ref.model)}"
    finally:
        job.close()


#: the fast tier: one kill of each perception service mid-job, two tiny demos
@pytest.mark.timeout(900)
@pytest.mark.parametrize("victim", ["tracking", "handpose"])
def test_fault_one_kill_bundles(tmp_path, tiny_ref, victim):
    run_bundles(tmp_path, tiny_ref, victim, n_kills=1, seed=14)


#: the slow tier (make test-slow, in CI): five seeded moments per perception service, six tiny demos (MATRIX_BUNDLES)
@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("victim", ["tracking", "handpose"])
def test_fault_matrix_bundles(tmp_path, matrix_ref, victim):
    run_bundles(tmp_path, matrix_ref, victim, n_kills=5, seed=1400)
