"""Faults with plain processes on loopback (no Docker): router restart, kill -9 of tracking / learner mid-job.

The router-restart test measures how long Bus sessions (clients and peers) need after the router comes
back until publish/subscribe works again; the deployment promise is < 5 s.
"""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import free_port, start_router

from bikvil_proto import Progress
from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig
from helpers import wait_for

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
        time.sleep(0.05)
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
        time.sleep(0.5)
        a.put(key, Progress(job="before", stage="s", done=1, total=1))
        assert wait_for(lambda: got, timeout=5), "pub/sub does not work before the restart"

        router.send_signal(signal.SIGKILL)             # the harshest router failure
        router.wait(10)
        time.sleep(1.0)                                # the sessions notice the loss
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
ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
PIPELINE = ["ingest", "tracking", "handpose", "learner"]
TASK = "place_spoon_1"
#: demos in the fault job (few, small: the point is that none is lost, not the model's quality)
FAULT_DEMOS = 3


def _adapter_missing() -> list[str]:
    return [s for s in PIPELINE if not (ROOT / "services" / s / f"bikvil_{s}" / "__main__.py").is_file()]


def _synth_options() -> list[str] | None:
    """Arguments of ``bikvil synth`` for small demos, or None when the command does not exist yet."""
    r = subprocess.run([str(ROOT / ".venv" / "bin" / "bikvil"), "synth", "--help"], capture_output=True, text=True)
    if r.returncode != 0:
        return None
    small = []
    for opt, val in (("--width", "320"), ("--height", "240"), ("--frames", "20")):
        if opt in r.stdout:
            small += [opt, val]
    return small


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


@pytest.mark.timeout(900)
def test_kill9_tracking_and_learner_mid_job_loses_no_demo(tmp_path):
    missing = _adapter_missing()
    if missing:
        pytest.skip(f"service adapters not written yet: {', '.join(missing)}")
    synth = _synth_options()
    if synth is None:
        pytest.skip("`bikvil synth` (the synthetic demo maker) does not exist yet")
    import httpx

    from bikvil_proto import Progress as Prog
    from bikvil_proto import TaskModelUpdate
    from bikvil_shared import topics

    out = tmp_path / "bundles"
    subprocess.run([str(ROOT / ".venv" / "bin" / "bikvil"), "synth", TASK, "--demos", str(FAULT_DEMOS),
                    "--out", str(out), *synth], check=True, cwd=ROOT, capture_output=True)
    bundles = sorted(out.glob("*.zip"))
    assert len(bundles) == FAULT_DEMOS

    port, http_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = start_router(port)
    env = dict(os.environ, BIKVIL_ZENOH_CONNECT=endpoint, BIKVIL_ZENOH_MODE="peer",
               BIKVIL_DATA_DIR=str(tmp_path / "data"), BIKVIL_INGEST_PORT=str(http_port),
               BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_LOG_LEVEL="INFO")
    (tmp_path / "logs").mkdir()
    procs = Procs(env, tmp_path / "logs")
    watcher = None
    try:
        for s in PIPELINE:
            procs.start(s)
        watcher = Bus("fault-watch", BusConfig(mode="peer", connect=[endpoint]), announce=False)
        assert wait_for(lambda: set(PIPELINE) <= {s for s, _ in watcher.alive()}, timeout=90, interval=0.5), \
            f"services not up: {watcher.alive()}\n" + "\n".join(procs.tail(s) for s in PIPELINE)
        progress: dict[str, list] = {"tracking": [], "learner": []}
        for svc in progress:
            watcher.subscribe(f"bikvil/progress/{svc}/**", lambda k, m, svc=svc: progress[svc].append(m), Prog)
        models: list[TaskModelUpdate] = []
        watcher.subscribe(topics.task_model(TASK), lambda k, m: models.append(m), TaskModelUpdate)
        url = f"http://127.0.0.1:{http_port}"
        assert wait_for(lambda: _http_ok(url), timeout=30, interval=0.3), procs.tail("ingest")
        ids = []
        for b in bundles:
            with b.open("rb") as f:
                r = httpx.post(f"{url}/v1/demos", data={"task": TASK}, files={"file": (b.name, f)}, timeout=120)
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])

        # 1. tracking dies while tracking a demo; it comes back under the same name
        assert wait_for(lambda: progress["tracking"], timeout=300, interval=0.1), \
            "tracking never reported progress\n" + procs.tail("tracking")
        procs.kill9("tracking")
        procs.start("tracking")
        # 2. the learner dies while learning; it comes back too
        assert wait_for(lambda: progress["learner"] or models, timeout=600, interval=0.1), \
            "the learner never started\n" + procs.tail("learner") + "\n" + _stages(url, ids)
        procs.kill9("learner")
        procs.start("learner")

        # the job completes: a model of every demo, and every demo learned
        assert wait_for(lambda: models and models[-1].model.n_demos >= FAULT_DEMOS, timeout=600, interval=0.5), \
            (f"no {FAULT_DEMOS}-demo model after the restarts (got {[m.model.n_demos for m in models]});\n"
             f"demos: {_stages(url, ids)}\n--- tracking\n{procs.tail('tracking')}\n--- learner\n{procs.tail('learner')}")
        assert wait_for(lambda: all(_stage(url, i) == "learned" for i in ids), timeout=60, interval=0.5), \
            _stages(url, ids)
        assert set(models[-1].model.demos) >= {_demo_name(url, i) for i in ids} or not models[-1].model.demos
    finally:
        if watcher is not None:
            watcher.close()
        procs.stop()
        _stop(router)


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
