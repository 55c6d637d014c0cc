"""The fault tests' kit: pipeline services as local processes on one router (no Docker), uploads, the checks.

``Job(tmp_path, services, env)`` starts a router and the services (each under a fixed instance name, like a
restarted container), an HTTP client of ingest and a watching bus session; ``kill_restart`` SIGKILLs a service
(or the router) and starts it again; ``learned_once`` is the verdict: every demo learned exactly once.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_port, start_router, wait_for

from bikvil_shared.bus import Bus
from bikvil_shared.config import BusConfig

#: the deployment promise: services work again this long after the router is back
RECONNECT_LIMIT_S = 5.0


def stop_proc(p: subprocess.Popen, sig=signal.SIGTERM) -> None:
    """Stop ``p`` by ``sig`` (SIGKILL after 10 s)."""
    if p.poll() is None:
        p.send_signal(sig)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


#: the repository (the services run from it), the processes of the perception pipeline, the task of every job
ROOT = Path(__file__).resolve().parents[1]
PIPELINE = ["ingest", "tracking", "handpose", "learner"]
TASK = "place_spoon_1"


def _adapter_missing() -> list[str]:
    return [s for s in PIPELINE if not (ROOT / "services" / s / f"bikvil_{s}" / "__main__.py").is_file()]


SYNTH = ("import typer; from bikvil_synth import cli; app = typer.Typer(); app.callback()(lambda: None); "
         "cli.register(app); app()")


def synth(out, demos: int) -> list:
    """``bikvil synth place_spoon_1 --trajectories-only``: ground-truth trajectory .npz files."""
    if importlib.util.find_spec("bikvil_synth.cli") is None:
        pytest.skip("the synthetic demo maker (bikvil_synth.cli) does not exist yet")
    # the synth plugin alone (the `bikvil` entry point loads every plugin; one half-written one breaks it)
    cmd = [sys.executable, "-c", SYNTH, "synth", TASK, "--demos", str(demos), "--out", str(out), "--trajectories-only"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, f"bikvil synth failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    files = sorted(p for p in out.glob("demo_*.npz") if not p.name.endswith(".truth.npz"))
    assert len(files) == demos, f"bikvil synth wrote {files}"
    return files


#: the perception cases' bundles: every TINY_STEP-th frame of a scripted demo (5 fps, ~32 frames) rendered at
#: 160x120 px as PNG frames
TINY_SIZE = (160, 120)
TINY_STEP = 3
#: demos of the one-kill bundle cases (fast tier)
TINY_DEMOS = (0, 1)
#: the six demos of the five-kill bundle matrix (slow tier): at TINY_SIZE tracking finds one object above the table
#: in demos 2 and 4, and handpose misses the right hand in 61-79 % of the steps of demos 3, 9 and 10 (the learner
#: refuses them), so those are left out: the matrix judges fault tolerance, not perception at 160x120
MATRIX_BUNDLES = (0, 1, 5, 6, 7, 8)


def tiny_bundles(out: Path, demos: tuple[int, ...], size: tuple[int, int] = TINY_SIZE) -> list[Path]:
    """Demos ``demos`` (indices) of place_spoon_1 (seed 0) as bundle zips of ``size`` (px) at 1/TINY_STEP of the
    script's frame rate (the ground truth written beside them is unused)."""
    if importlib.util.find_spec("bikvil_synth.bundle_writer") is None:
        pytest.skip("the synthetic renderer (bikvil_synth.bundle_writer) does not exist yet")
    from dataclasses import replace

    from bikvil_synth.bundle_writer import write_bundle
    from bikvil_synth.world import generate_one

    w, h, k = *size, TINY_STEP
    out_files = []
    for i in demos:
        sd = generate_one(TASK, i, 0)
        sd = replace(sd, fps=sd.fps / k, poses={o: p[::k] for o, p in sd.poses.items()},
                     hands={n: j[::k] for n, j in sd.hands.items()}, segment=(0, -1),
                     grasps={n: [(a // k, b // k, o) for a, b, o in g] for n, g in sd.grasps.items()})
        out_files.append(write_bundle(sd, out, fmt="zip", width=w, height=h, video=False, with_flow=False))
    return out_files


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
            stop_proc(p)

    def tail(self, name: str, n: int = 25) -> str:
        try:
            return "\n".join((self.log_dir / f"{name}.log").read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


class Job:
    """Router + the given services as processes, an HTTP client of ingest and a watching Zenoh session."""

    def __init__(self, tmp_path, services: list[str], env: dict[str, str] | None = None):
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
                   BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_LOG_LEVEL="INFO", **(env or {}))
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
        try:   # a service that cannot start (a skip) or never comes up stops the others and the router
            for x in services:
                self.procs.start(x)
            assert wait_for(lambda: set(services) <= {a for a, _ in self.watch.alive()}, timeout=120,
                            interval=0.5), \
                f"services not up: {self.watch.alive()}\n" + "\n".join(self.procs.tail(x) for x in services)
            assert wait_for(lambda: _http_ok(self.url), timeout=30, interval=0.3), self.procs.tail("ingest")
        except BaseException:
            self.close()
            raise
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
        if svc == "ingest":
            assert wait_for(lambda: _http_ok(self.url), timeout=60, interval=0.2), self.procs.tail("ingest")

    def assert_complete(self, n: int, timeout: float) -> None:
        """A model of all ``n`` demos arrives and every uploaded demo is learned: none was lost."""
        final = ("learned", "failed")
        done = wait_for(lambda: all(stage_of(self.url, i) in final for i in self.ids), timeout=timeout, interval=0.5)
        assert done, (f"demos lost after the restart (stuck in the pipeline for {timeout:.0f} s): "
                      f"{_stages(self.url, self.ids)}\n"
                      + "\n".join(f"--- {x}\n{self.procs.tail(x, 8)}" for x in self.services))
        failed = {i: _demo(self.url, i)["messages"][-1] for i in self.ids if stage_of(self.url, i) == "failed"}
        assert not failed, f"demos failed (not a fault-tolerance problem, the pipeline refused them): {failed}"
        ok = wait_for(lambda: self.models and self.models[-1].model.n_demos >= n, timeout=60, interval=0.5)
        assert ok, (f"no {n}-demo model after the restart (got {[m.model.n_demos for m in self.models]});\n"
                    f"demos: {_stages(self.url, self.ids)}\n"
                    + "\n".join(f"--- {x}\n{self.procs.tail(x)}" for x in self.services))
        assert wait_for(lambda: all(stage_of(self.url, i) == "learned" for i in self.ids), timeout=60, interval=0.5), \
            _stages(self.url, self.ids)
        learned = set(self.models[-1].model.demos)   # the model names its demos (ingest ids or names)
        if learned:
            lost = [i for i in self.ids if i not in learned and _demo(self.url, i).get("name") not in learned]
            assert not lost, f"demos {lost} are missing from the model's demos {sorted(learned)}"

    def close(self) -> None:
        self.watch.close()
        self.procs.stop()
        stop_proc(self.router)


def _http_ok(url: str) -> bool:
    import httpx

    try:
        return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def _demo(url: str, demo_id: str) -> dict:
    import httpx

    return httpx.get(f"{url}/v1/demos/{demo_id}", timeout=5).json()


def stage_of(url: str, demo_id: str) -> str:
    return _demo(url, demo_id).get("stage", "?")


def _stages(url: str, ids: list[str]) -> str:
    try:
        return ", ".join(f"{i}: {stage_of(url, i)}" for i in ids)
    except Exception as e:
        return f"(ingest unreachable: {e})"


#: faster retries and deadlines than the defaults, so a run after faults finishes in test time
FAST_RETRY = {"BIKVIL_INGEST_RETRY_BASE_S": "0.2", "BIKVIL_INGEST_RETRY_CAP_S": "2",
              "BIKVIL_INGEST_RETRY_TICK_S": "0.2", "BIKVIL_INGEST_MAX_ATTEMPTS": "1000",
              "BIKVIL_INGEST_LEARN_DEADLINE_S": "30", "BIKVIL_INGEST_PERCEPTION_DEADLINE_S": "120"}


def demo_ids(files) -> list[str]:
    """The ids ingest gives the files (the first 12 hex digits of their SHA-256)."""
    return [hashlib.sha256(f.read_bytes()).hexdigest()[:12] for f in files]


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


def watch_statuses(job: Job) -> list:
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


def kill_restart(job: Job, victim: str) -> None:
    """SIGKILL ``victim`` and start it again (the router: on its port, every service's token back within 5 s)."""
    if victim == "router":
        back = _restart_router(job)
        assert back < RECONNECT_LIMIT_S, f"services back {back:.1f} s after the router (limit 5 s)"
    else:
        job.procs.kill9(victim)
        job.procs.start(victim)
        if victim == "ingest":     # the demos' stages are read over its HTTP API: wait until it answers again
            assert wait_for(lambda: _http_ok(job.url), timeout=60, interval=0.2), \
                f"ingest not answering 60 s after its restart\n{job.procs.tail('ingest')}"


def _finals(seen: list, ids: list[str]) -> dict[str, list[str]]:
    """Per demo, the final stages ingest's DemoStatus entered, in order (a message update in a stage is no entry)."""
    out: dict[str, list[str]] = {i: [] for i in ids}
    last: dict[str, str] = {}
    for m in list(seen):
        if m.demo not in out or m.service:     # ingest's own statuses; other services name themselves
            continue
        if m.stage in ("learned", "failed") and last.get(m.demo) != m.stage:
            out[m.demo].append(m.stage)
        last[m.demo] = m.stage
    return out


def learned_once(job: Job, files, tmp_path, seen: list | None = None, ingest_latencies: bool = True):
    """Every demo learned exactly once: ingest's stages, the final model's demo list, the learner's store and the
    pipeline's counters in /metrics; returns that model. ``ingest_latencies`` False: ingest was restarted and may
    have had nothing to hand over since (a kill after the last hand-over), so its own stage latencies, which a
    process keeps from its start, are not asked for."""
    import httpx

    assert sorted(job.ids) == sorted(demo_ids(files))
    job.assert_complete(len(files), timeout=600)
    if seen is not None:
        assert wait_for(lambda: all(f == ["learned"] for f in _finals(seen, job.ids).values()), timeout=30), \
            f"final stages entered per demo (each exactly once: learned): {_finals(seen, job.ids)}"
    final = [m for m in job.models if sorted(m.model.demos) == sorted(job.ids)]
    assert final, f"no model of exactly the {len(files)} demos: {[m.model.demos for m in job.models]}"
    model = final[-1].model
    assert len(model.demos) == len(set(model.demos)) == len(files), f"a demo learned twice: {model.demos}"
    stored = sorted(p.stem for p in (tmp_path / "data" / "learner" / TASK / "demos").glob("*.npz"))
    assert stored == sorted(job.ids), f"the learner's store: {stored}"
    text = httpx.get(f"{job.url}/metrics", timeout=10).text      # the pipeline's counters (Prometheus)
    assert f'bikvil_demos{{stage="learned"}} {len(files)}' in text, text
    if ingest_latencies:
        assert 'bikvil_stage_seconds_count{service="ingest"' in text, text
    assert wait_for(lambda: 'stage="learn"' in httpx.get(f"{job.url}/metrics", timeout=10).text, timeout=60,
                    interval=0.5), "the learner's latencies never appeared in /metrics"
    return model


def model_differs(a, b) -> list[str]:
    """The TaskModel fields in which ``a`` and ``b`` differ (headers aside)."""
    import msgspec

    from bikvil_proto import encode
    return [f for f in a.__struct_fields__ if f != "header"
            and encode(msgspec.structs.asdict(a)[f]) != encode(msgspec.structs.asdict(b)[f])]
