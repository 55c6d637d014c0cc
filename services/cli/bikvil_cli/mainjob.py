"""``bikvil main-job``: set up nothing more, run the whole system on the embedded default, end to end.

1. the synthetic world renders ``--demos`` RGB-D demo bundles of ``--task``;
2. ``bikvil up`` processes start (router, recorder, ingest, tracking, handpose, learner, controller);
3. every bundle is uploaded over HTTP to ingest; perception turns it into trajectories;
4. a separate Zenoh client receives the task model on ``bikvil/task/<task>/model``;
5. the model is saved as JSON and drawn (HMSR graph, constraints);
6. the controller is remote-operated (load, set_scene, start, heartbeat) to reproduce the task in a new
   scene (other object instances), and the synthetic world judges the result; optionally that run (the
   controller's state stream) is replayed in MuJoCo to a video;
7. the paths of the model, pictures, video and MCAP recording are printed.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import msgspec
import typer

from bikvil_shared import topics
from bikvil_shared.controller_client import ControllerClient, ControllerRefused

from .local import LocalStack
from .pipeline import JobResult, make_bundles, upload, wait_http

#: every service the main job needs on the bus
NEEDED = ("ingest", "tracking", "handpose", "learner", "controller", "recorder")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _auth(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"} if token else {}


def demo_stage(url: str, demo_id: str, token: str = "") -> str:
    import httpx

    try:
        return httpx.get(f"{url}/v1/demos/{demo_id}", headers=_auth(token), timeout=10).json().get("stage", "")
    except (httpx.HTTPError, ValueError):
        return ""


def stage_seconds(bus) -> dict[str, float]:
    """``<service>_<stage>_s`` → seconds summed over the pipeline's instances: the stage latencies in every
    service's status (``bikvil/status/**``, what ingest's ``GET /metrics`` shows)."""
    from bikvil_proto.common import ServiceStatus

    out: dict[str, float] = {}
    for st in bus.request_all(topics.SERVICE_STATUS.all(), timeout=2.0):
        if isinstance(st, ServiceStatus):
            for stage, d in st.latency_s.items():
                k = f"{st.service}_{stage}_s"
                out[k] = out.get(k, 0.0) + float(d.get("sum", 0.0))
    return out


def demo_problem(url: str, demo_id: str, token: str = "") -> str:
    import httpx

    try:
        j = httpx.get(f"{url}/v1/demos/{demo_id}", headers=_auth(token), timeout=10).json()
        return f"{j.get('name', demo_id)}: {(j.get('messages') or ['?'])[-1]}"
    except (httpx.HTTPError, ValueError) as e:
        return f"{demo_id}: {e}"


#: the main job's operator name (in the command and heartbeat keys; a certificate's CN on a secured bus)
OPERATOR = "operator"


def render_video(states: list, scene, sd, path: Path) -> Path | None:
    """The judged run (the controller's ``states``) replayed in MuJoCo to an mp4 (:mod:`.replay`); None if
    rendering is unavailable here."""
    from bikvil_controller.render import RenderUnavailable

    from .replay import ReplayError, replay_video

    try:
        return replay_video(states, scene, sd, path)
    except (RenderUnavailable, ReplayError) as e:
        typer.echo(f"  video: not rendered ({e})")
        return None


def run_job(task: str, demos: int, seed: int, out: Path, width: int, height: int, video: bool,
            timeout: float, masks: bool = False) -> JobResult:
    """The whole job; ``masks``: upload the bundles with their synthetic masks (comparison only; by default
    ``masks/`` is stripped before upload, as a real recording has none)."""
    from bikvil_proto.demo import DemoTrajectory
    from bikvil_proto.model import TaskModelUpdate
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    res = JobResult(out=out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    res.bundles = make_bundles(task, demos, seed, out / "bundles", width, height)
    if not masks:
        from .newscene import strip_masks
        for b in res.bundles:
            strip_masks(b)
    res.timings["render_s"] = time.time() - t0

    port, http_port = _free_port(), _free_port()
    data = out / "data"
    env = dict(os.environ, BIKVIL_DATA_DIR=str(data), BIKVIL_INGEST_PORT=str(http_port),
               BIKVIL_HEARTBEAT_TIMEOUT=os.environ.get("BIKVIL_HEARTBEAT_TIMEOUT", "0.5"))
    stack = LocalStack(port, env=env, log_dir=data / "logs").start()
    typer.echo(f"services: {', '.join(stack.procs)} (logs in {stack.log_dir})")
    missing = [s for s in NEEDED if s in stack.skipped]
    if missing:
        stack.stop()
        raise RuntimeError(f"these services are not installed here: {', '.join(missing)} (run `make setup`)")
    bus = None
    try:
        bus = Bus("main-job", BusConfig(mode="client", connect=[stack.endpoint]), announce=False)
        updates: list[TaskModelUpdate] = []
        bus.subscribe(topics.TASK_MODEL.key(task=task), lambda k, m: updates.append(m))
        traj_at: dict[str, float] = {}   # demo → when its trajectories reached the bus (upload → trajectories)
        bus.subscribe(topics.DEMO_TRAJECTORY.all(task=task),
                      lambda k, m: traj_at.setdefault(topics.DEMO_TRAJECTORY.parse(k)["demo"], time.time()),
                      DemoTrajectory)
        url = f"http://127.0.0.1:{http_port}"
        wait_http(url, 120)
        from bikvil_ingest.auth import local_token
        token = local_token(env)     # the token the local ingest generated in its data directory (or "")
        end = time.time() + 120
        while time.time() < end and not set(NEEDED) <= {s for s, _ in bus.alive()}:
            time.sleep(0.5)
        t1 = time.time()
        ids = [upload(url, task, b, token)["id"] for b in res.bundles]
        typer.echo(f"uploaded {len(ids)} bundles to {url}")
        with typer.progressbar(length=demos, label="perception + learning") as bar:
            finished: dict[str, str] = {}
            end = time.time() + timeout
            while time.time() < end and len(finished) < len(ids):
                for i in ids:
                    if i not in finished:
                        stage = demo_stage(url, i, token)
                        if stage in ("learned", "failed"):
                            finished[i] = stage
                            bar.update(1)
                exited = stack.exited()
                if exited:
                    raise RuntimeError(f"service(s) exited: {exited}; see {stack.log_dir}")
                time.sleep(1.0)
        failed = [i for i, st in finished.items() if st == "failed"]
        if failed:
            res.notes.append(f"{len(failed)} demo(s) failed in perception/learning: "
                             + "; ".join(demo_problem(url, i, token) for i in failed))
        if len(finished) < len(ids):
            raise TimeoutError(f"{len(ids) - len(finished)} demo(s) still in the pipeline after {timeout:.0f} s; "
                               f"see {stack.log_dir}")
        time.sleep(1.0)
        if not updates:
            raise RuntimeError(f"no task model was published (all demos failed?): {'; '.join(res.notes)}")
        res.timings["upload_to_model_s"] = time.time() - t1
        if traj_at:
            res.timings["upload_to_trajectories_s"] = max(traj_at.values()) - t1
        res.stages = stage_seconds(bus)
        model = updates[-1].model

        from bikvil_learner.model import model_to_json
        from bikvil_learner.render import draw_graph

        res.model_json = out / "model.json"
        res.model_json.write_text(json.dumps(model_to_json(model), indent=1))
        res.pictures.append(draw_graph(model, out / "graph.svg"))
        try:
            from bikvil_learner.render_constraints import draw_constraints, masters
            for m in masters(model)[:2]:
                res.pictures.append(draw_constraints(model, m, out / f"constraints_{m}.png"))
        except Exception as e:  # pictures are a convenience; the job goes on
            res.notes.append(f"constraint pictures skipped: {e}")

        from .truthcheck import compare, describe, truth_model

        learned = [b.name.split(".")[0] for b, i in zip(res.bundles, ids) if finished.get(i) == "learned"]
        res.graph_check = compare(model, truth_model(task, seed, demos, learned))
        res.graph_check["demos_learned"] = learned
        (out / "graph_check.json").write_text(json.dumps(res.graph_check, indent=1))
        res.notes.append(f"graph: {describe(res.graph_check)} (learned from {len(learned)} of {demos} demos)")

        from bikvil_synth.judge import judge_run, settings as judge_settings

        from .newscene import perceive_http, snapshot

        snap_path, _, sd_new = snapshot(task, seed, out / "new_scene", width, height)
        t2 = time.time()
        scene = perceive_http(url, task, snap_path, token)        # the head camera's snapshot, perceived
        res.timings["scene_perception_s"] = time.time() - t2
        (out / "scene.json").write_text(json.dumps(msgspec.to_builtins(scene), indent=1))
        res.notes.append(f"new scene: perceived {', '.join(o.name for o in scene.objects)} from the head camera "
                         f"({snap_path})")
        t2 = time.time()
        op = ControllerClient(bus, operator=OPERATOR)
        op.load(task=task)
        op.set_scene(scene)
        op.run("start", timeout=180)
        res.timings["reproduction_s"] = time.time() - t2
        res.success, detail = judge_run(task, scene, op.run_states, sd_new, judge_settings())   # ground truth judges
        res.notes.append(f"reproduction: {json.dumps(detail)}")
        (out / "reproduction.json").write_text(json.dumps({"success": res.success, **detail}, indent=1))
        if video:
            t3 = time.time()
            res.video = render_video(op.run_states, scene, sd_new, out / "reproduction.mp4")
            res.timings["video_s"] = time.time() - t3
    finally:
        if bus is not None:
            bus.close()
        stack.stop()
    res.recordings = sorted((data / "recordings").glob("*.mcap"))
    return res


def main_job(task: str = typer.Option("place_spoon_1", help="synthetic task style"),
             demos: int = typer.Option(6, help="number of demonstrations"),
             seed: int = typer.Option(0, help="seed of the synthetic world"),
             out: Path = typer.Option(Path("out/main-job"), help="output directory"),
             width: int = typer.Option(640, help="render width (px)"),
             height: int = typer.Option(480, help="render height (px)"),
             video: bool = typer.Option(True, help="replay the judged reproduction to an mp4 (MuJoCo, EGL)"),
             timeout: float = typer.Option(1800, help="seconds to wait for the model"),
             with_masks: bool = typer.Option(False, "--with-masks", help="also run the job with the bundles' "
                                             "synthetic masks uploaded (into OUT/with-masks) and print both")):
    """Run the whole pipeline end to end on the embedded default and print where the results are.

    The bundles are uploaded without masks and the new scene is perceived from the robot's head camera; the
    synthetic ground truth only judges (graph_check.json, the success line)."""
    import signal

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)   # so the services are stopped on SIGTERM too
    try:
        res = run_job(task, demos, seed, out.resolve(), width, height, video, timeout)
        masked = run_job(task, demos, seed, out.resolve() / "with-masks", width, height, False, timeout,
                         masks=True) if with_masks else None
    except (RuntimeError, TimeoutError, ValueError, ControllerRefused) as e:
        typer.echo(f"main job failed: {e}", err=True)
        raise typer.Exit(1)
    except KeyboardInterrupt:
        typer.echo("main job interrupted; services stopped", err=True)
        raise typer.Exit(130)
    typer.echo("")
    typer.echo(f"model:        {res.model_json}")
    for p in res.pictures:
        typer.echo(f"picture:      {p}")
    typer.echo(f"video:        {res.video or '(not rendered)'}")
    for r in res.recordings:
        typer.echo(f"recording:    {r}")
    typer.echo(f"bundles:      {res.out / 'bundles'} ({len(res.bundles)})")
    for n in res.notes:
        typer.echo(f"note:         {n}")
    typer.echo("timings:      " + ", ".join(f"{k} {v:.1f}" for k, v in res.timings.items()))
    if masked is not None:
        for n in masked.notes:
            typer.echo(f"with masks:   {n}")
        typer.echo(f"with masks:   success {masked.success} ({masked.out})")
    typer.echo(f"success:      {res.success}"
               + ("  (the pipeline ran; the reproduction missed its criterion, see reproduction.json)"
                  if res.success is False else ""))


def register(app: typer.Typer) -> None:
    app.command("main-job")(main_job)
