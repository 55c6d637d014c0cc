"""Faults with plain processes on loopback (no Docker): router restart, kill -9 of tracking / learner mid-job.

The router-restart test measures how long Bus sessions (clients and peers) need after the router comes
back until publish/subscribe works again; the deployment promise is < 5 s.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import free_port, start_router

from bikvil_proto import Progress
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
from helpers import wait_for, wait_subscribed

#: the deployment promise: services work again this long after the router is back
RECONNECT_LIMIT_S = 5.0


def _stop(p: subprocess.Popen, sig=signal.SIGTERM) -> None:
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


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
        _stop(router)


# ---- kill -9 of tracking and of learner mid-job ---------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[2]
PIPELINE = ["ingest", "tracking", "handpose", "learner"]
TASK = "place_spoon_1"
#: demos in the fault job (few, small: the point is that none is lost, not the model's quality)
FAULT_DEMOS = 3


def _adapter_missing() -> list[str]:
    return [s for s in PIPELINE if not (ROOT / "services" / s / f"bikvil_{s}" / "__main__.py").is_file()]


SYNTH = ("import typer; from bikvil_synth import cli; app = typer.Typer(); app.callback()(lambda: None); "
         "cli.register(app); app()")


def synth(out, demos: int, trajectories_only: bool = False) -> list:
    """``bikvil synth place_spoon_1``: bundle zips (default) or ground-truth trajectory .npz files."""
    if importlib.util.find_spec("bikvil_synth.cli") is None:
        pytest.skip("the synthetic demo maker (bikvil_synth.cli) does not exist yet")
    # the synth plugin alone (the `bikvil` entry point loads every plugin; one half-written one breaks it)
    cmd = [sys.executable, "-c", SYNTH, "synth", TASK, "--demos", str(demos), "--out", str(out)]
    r = subprocess.run(cmd + (["--trajectories-only"] if trajectories_only else []), cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, f"bikvil synth failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    if trajectories_only:
        files = sorted(p for p in out.glob("demo_*.npz") if not p.name.endswith(".truth.npz"))
    else:
        files = [Path(shutil.make_archive(str(d), "zip", root_dir=d))
                 for d in sorted(p for p in (out / "bundles").iterdir() if p.is_dir())]
    assert len(files) == demos, f"bikvil synth wrote {files}"
    return files


class Procs:
    """Pipeline services as local processes on one router; each keeps its instance name across restarts
    (like a restarted container or pod, whose hostname stays)."""

    def __init__(self, env: dict[str, str], log_dir):
        from bikvil_cli.local import service_command

        self.env, self.log_dir, self.cmd = env, log_dir, service_command
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str) -> subprocess.Popen:
        cmd = self.cmd(name)
        if cmd is None:
            pytest.skip(f"{name} cannot run here (no handpose environment?)")
        log = open(self.log_dir / f"{name}.log", "ab")
        self.procs[name] = subprocess.Popen(cmd, env=dict(self.env, BIKVIL_INSTANCE=f"{name}-fault"),
                                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        return self.procs[name]

    def kill9(self, name: str) -> None:
        p = self.procs[name]
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)

    def stop(self) -> None:
        for p in self.procs.values():
            _stop(p)

    def tail(self, name: str, n: int = 25) -> str:
        try:
            return "\n".join((self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


class Job:
    """Router + the given services as processes, an HTTP client of ingest and a watching Zenoh session."""

    def __init__(self, tmp_path, services: list[str]):
        missing = [x for x in _adapter_missing() if x in services]
        if missing:
            pytest.skip(f"service adapters not written yet: {', '.join(missing)}")
        from bikvil_proto import Progress as Prog
        from bikvil_proto.model import TaskModelUpdate
        from bikvil_shared import topics

        port, http_port = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.url = f"http://127.0.0.1:{http_port}"
        self.router = start_router(port)
        env = dict(os.environ, BIKVIL_ZENOH_CONNECT=self.endpoint, BIKVIL_ZENOH_MODE="peer",
                   BIKVIL_DATA_DIR=str(tmp_path / "data"), BIKVIL_INGEST_PORT=str(http_port),
                   BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_LOG_LEVEL="INFO")
        (tmp_path / "logs").mkdir(exist_ok=True)
        self.procs = Procs(env, tmp_path / "logs")
        self.services = services
        self.watch = Bus("fault-watch", BusConfig(mode="peer", connect=[self.endpoint]), announce=False)
        self.progress: dict[str, list] = {s: [] for s in services}
        for svc in services:
            self.watch.subscribe(topics.PROGRESS.all(service=svc), lambda k, m, svc=svc: self.progress[svc].append(m),
                                 Prog)
        self.models: list = []
        self.watch.subscribe(topics.TASK_MODEL.key(task=TASK), lambda k, m: self.models.append(m), TaskModelUpdate)
        for x in services:
            self.procs.start(x)
        assert wait_for(lambda: set(services) <= {a for a, _ in self.watch.alive()}, timeout=120, interval=0.5), \
            f"services not up: {self.watch.alive()}\n" + "\n".join(self.procs.tail(x) for x in services)
        assert wait_for(lambda: _http_ok(self.url), timeout=30, interval=0.3), self.procs.tail("ingest")
        self.ids: list[str] = []

    def upload(self, files) -> None:
        import httpx

        for f in files:
            with f.open("rb") as fh:
                r = httpx.post(f"{self.url}/v1/demos", data={"task": TASK}, files={"file": (f.name, fh)},
                               timeout=120)
            assert r.status_code == 201, f"upload of {f.name}: {r.status_code} {r.text}"
            self.ids.append(r.json()["id"])

    def kill_mid_job(self, svc: str, timeout: float) -> None:
        """kill -9 ``svc`` once it reports progress on a job."""
        assert wait_for(lambda: self.progress[svc], timeout=timeout, interval=0.05), \
            f"{svc} never reported progress\n{self.procs.tail(svc)}\n{_stages(self.url, self.ids)}"
        self.procs.kill9(svc)

    def restart_mid_job(self, svc: str, timeout: float) -> None:
        """kill -9 ``svc`` once it reports progress on a job, then start it again under the same name."""
        self.kill_mid_job(svc, timeout)
        self.procs.start(svc)

    def assert_complete(self, n: int, timeout: float) -> None:
        """A model of all ``n`` demos arrives and every uploaded demo is learned: none was lost."""
        final = ("learned", "failed")
        done = wait_for(lambda: all(_stage(self.url, i) in final for i in self.ids), timeout=timeout, interval=0.5)
        assert done, (f"demos lost after the restart (stuck in the pipeline for {timeout:.0f} s): "
                      f"{_stages(self.url, self.ids)}\n"
                      + "\n".join(f"--- {x}\n{self.procs.tail(x, 8)}" for x in self.services))
        failed = {i: _demo(self.url, i)["messages"][-1] for i in self.ids if _stage(self.url, i) == "failed"}
        assert not failed, f"demos failed (not a fault-tolerance problem, the pipeline refused them): {failed}"
        ok = wait_for(lambda: self.models and self.models[-1].model.n_demos >= n, timeout=60, interval=0.5)
        assert ok, (f"no {n}-demo model after the restart (got {[m.model.n_demos for m in self.models]});\n"
                    f"demos: {_stages(self.url, self.ids)}\n"
                    + "\n".join(f"--- {x}\n{self.procs.tail(x)}" for x in self.services))
        assert wait_for(lambda: all(_stage(self.url, i) == "learned" for i in self.ids), timeout=60, interval=0.5), \
            _stages(self.url, self.ids)
        learned = set(self.models[-1].model.demos)   # the model names its demos (ingest ids or names)
        if learned:
            lost = [i for i in self.ids if i not in learned and _demo(self.url, i).get("name") not in learned]
            assert not lost, f"demos {lost} are missing from the model's demos {sorted(learned)}"

    def close(self) -> None:
        self.watch.close()
        self.procs.stop()
        _stop(self.router)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_kill9_learner_mid_job_loses_no_demo(tmp_path):
    """Trajectories straight to the learner; the learner dies while learning, more demos are accepted while it
    is down (ingest has them), then it is restarted: every demo must end up in the model."""
    files = synth(tmp_path / "synth", 6, trajectories_only=True)
    job = Job(tmp_path, ["ingest", "learner"])
    try:
        job.upload(files[:3])
        job.kill_mid_job("learner", timeout=120)
        job.upload(files[3:])
        job.procs.start("learner")
        job.assert_complete(len(files), timeout=120)
    finally:
        job.close()


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.timeout(1800)
def test_kill9_tracking_mid_job_loses_no_demo(tmp_path):
    """Rendered bundles through perception; tracking dies while tracking a demo and is restarted."""
    files = synth(tmp_path / "synth", FAULT_DEMOS)
    job = Job(tmp_path, PIPELINE)
    try:
        job.upload(files)
        job.restart_mid_job("tracking", timeout=300)
        job.assert_complete(len(files), timeout=300)
    finally:
        job.close()


def _http_ok(url: str) -> bool:
    import httpx

    try:
        return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def _demo(url: str, demo_id: str) -> dict:
    import httpx

    return httpx.get(f"{url}/v1/demos/{demo_id}", timeout=5).json()


def _stage(url: str, demo_id: str) -> str:
    return _demo(url, demo_id).get("stage", "?")


def _demo_name(url: str, demo_id: str) -> str:
    d = _demo(url, demo_id)
    return d.get("demo") or d.get("name") or demo_id


def _stages(url: str, ids: list[str]) -> str:
    try:
        return ", ".join(f"{i}: {_stage(url, i)}" for i in ids)
    except Exception as e:
        return f"(ingest unreachable: {e})"


# ---- the fault matrix: SIGKILL at seeded moments of a six-demo upload, for every pipeline process ------------------
# A "moment" is the n-th DemoStatus seen on the bus (every stage change of every demo), drawn from a seeded generator:
# reproducible without fixed sleeps. After each kill the process is started again. Disk full during an upload is
# tests/security/test_enospc.py (507, nothing kept, a retry accepted as new).
import hashlib  # noqa: E402
import random  # noqa: E402
import threading  # noqa: E402

#: faster retries and deadlines than the defaults, so a run after faults finishes in test time
FAST_RETRY = {"BIKVIL_INGEST_RETRY_BASE_S": "0.2", "BIKVIL_INGEST_RETRY_CAP_S": "2", "BIKVIL_INGEST_RETRY_TICK_S": "0.2",
              "BIKVIL_INGEST_MAX_ATTEMPTS": "1000",
              "BIKVIL_INGEST_LEARN_DEADLINE_S": "30", "BIKVIL_INGEST_PERCEPTION_DEADLINE_S": "120"}
MATRIX_DEMOS = 6


def _demo_ids(files) -> list[str]:
    return [hashlib.sha256(f.read_bytes()).hexdigest()[:12] for f in files]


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


class Uploader(threading.Thread):
    """Uploads the files one by one; a refused connection (ingest just killed) is retried until 200/201."""

    def __init__(self, url: str, files):
        super().__init__(daemon=True)
        self.url, self.files, self.ids, self.error = url, files, [], None

    def run(self) -> None:
        import httpx

        try:
            for f in self.files:
                end = time.monotonic() + 180
                while True:
                    try:
                        with f.open("rb") as fh:
                            r = httpx.post(f"{self.url}/v1/demos", data={"task": TASK}, files={"file": (f.name, fh)},
                                           timeout=120)
                        if r.status_code in (200, 201):
                            self.ids.append(r.json()["id"])
                            break
                    except httpx.HTTPError:
                        pass
                    if time.monotonic() > end:
                        raise TimeoutError(f"upload of {f.name} never accepted")
                    time.sleep(0.2)   # a retry interval, not a wait for an event
        except Exception as e:  # noqa: BLE001
            self.error = e


def _statuses(job: Job) -> list:
    from bikvil_proto.demo import DemoStatus
    from bikvil_shared import topics

    seen: list = []
    job.watch.subscribe(topics.DEMO_STATUS.all(task=TASK), lambda k, m: seen.append(m), DemoStatus)
    return seen


def _restart_router(job: Job) -> float:
    """SIGKILL the router, start it on the same port; seconds until every service's token is back."""
    port = int(job.endpoint.rsplit(":", 1)[1])
    job.router.send_signal(signal.SIGKILL)
    job.router.wait(10)
    job.router = start_router(port)
    t0 = time.monotonic()
    probe = Bus("fault-probe", BusConfig(mode="client", connect=[job.endpoint]), announce=False)
    try:
        ok = wait_for(lambda: set(job.services) <= {s for s, _ in probe.alive(timeout=0.5)}, timeout=30, interval=0.05)
    finally:
        probe.close()
    assert ok, f"services not back after the router restart: {job.services}"
    return time.monotonic() - t0


def run_matrix(tmp_path, victim: str, n_kills: int, seed: int, bundles: bool) -> None:
    files = synth(tmp_path / "synth", MATRIX_DEMOS if not bundles else FAULT_DEMOS, trajectories_only=not bundles)
    services = PIPELINE if bundles else ["ingest", "learner"]
    os.environ.update(FAST_RETRY)
    try:
        job = Job(tmp_path, services)
    finally:
        for k in FAST_RETRY:
            os.environ.pop(k, None)
    rng = random.Random(seed)
    per_demo = 6 if bundles else 4          # DemoStatus messages one demo causes (about)
    moments = sorted(rng.sample(range(1, per_demo * len(files)), n_kills))
    seen = _statuses(job)
    up = Uploader(job.url, files)
    try:
        up.start()
        for m in moments:
            wait_for(lambda: len(seen) >= m or (not up.is_alive() and len(up.ids) == len(files)
                                                and all(_stage(job.url, i) == "learned" for i in up.ids)),
                     timeout=300, interval=0.05)
            if victim == "router":
                back = _restart_router(job)
                assert back < RECONNECT_LIMIT_S, f"services back {back:.1f} s after the router (limit 5 s)"
            else:
                job.procs.kill9(victim)
                job.procs.start(victim)
        up.join(300)
        assert up.error is None and len(up.ids) == len(files), f"uploads: {up.error} {up.ids}"
        job.ids = up.ids
        assert sorted(job.ids) == sorted(_demo_ids(files))
        job.assert_complete(len(files), timeout=600)
        final = [m for m in job.models if sorted(m.model.demos) == sorted(job.ids)]
        assert final, f"no model of exactly the {len(files)} demos: {[m.model.demos for m in job.models]}"
        model = final[-1].model
        assert len(model.demos) == len(set(model.demos)) == len(files), f"a demo learned twice: {model.demos}"
        stored = sorted(p.stem for p in (tmp_path / "data" / "learner" / TASK / "demos").glob("*.npz"))
        assert stored == sorted(job.ids), f"the learner's store: {stored}"
        import httpx
        text = httpx.get(f"{job.url}/metrics", timeout=10).text      # the pipeline's counters (Prometheus)
        assert f'bikvil_demos{{stage="learned"}} {len(files)}' in text, text
        assert 'bikvil_stage_seconds_count{service="ingest"' in text, text
        assert wait_for(lambda: 'stage="learn"' in httpx.get(f"{job.url}/metrics", timeout=10).text, timeout=60,
                        interval=0.5), "the learner's latencies never appeared in /metrics"
        if not bundles:
            from bikvil_learner.service import same_model
            assert same_model(model, _reference_model(files, _demo_ids(files))), \
                f"the model after {victim} kills differs from the fault-free model"
    finally:
        job.close()


#: the fast tier: one seeded kill per process
@pytest.mark.timeout(900)
@pytest.mark.parametrize("victim", ["ingest", "learner", "router"])
def test_fault_one_kill_trajectories(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=1, seed=14, bundles=False)


#: rendered bundles through perception take ~4 min of tracking per demo on a loaded 2-core machine: full tier.
#: Known failure (open): tracking SIGKILLed while tracking a demo, restarted, sent the frames again three times;
#: the restarted tracker never tracked that demo (the other demos are learned), see docs/reliability.md.
@pytest.mark.slow
@pytest.mark.long
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("victim", [pytest.param("tracking", marks=pytest.mark.xfail(
    reason="a demo re-sent to a restarted tracker is not tracked (open, docs/reliability.md)", strict=False)),
    "handpose"])
def test_fault_one_kill_bundles(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=1, seed=14, bundles=True)


#: the full tier: five seeded moments per process
@pytest.mark.slow
@pytest.mark.timeout(2400)
@pytest.mark.parametrize("victim", ["ingest", "learner", "router"])
def test_fault_matrix_trajectories(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=5, seed=1400, bundles=False)


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("victim", ["tracking", "handpose"])
def test_fault_matrix_bundles(tmp_path, victim):
    run_matrix(tmp_path, victim, n_kills=5, seed=1400, bundles=True)
