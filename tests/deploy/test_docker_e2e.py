"""Tier 2, Docker: build the images from the wheelhouse, bring the compose stack up through the Docker SDK,
check health, then run place-spoon end to end (HTTP upload → perception → learner → model on the bus →
controller by remote command) when those services exist. Skipped with the reason when no daemon answers.

    deploy/ci-docker.sh && .venv/bin/python -m pytest tests/deploy/test_docker_e2e.py -q -s

Figures (build and stack-up times, image sizes) are printed as ``name: value unit`` lines.
Environment: BIKVIL_E2E_DOCKER=0 skips; BIKVIL_E2E_KEEP=1 leaves the stack up.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import importlib.util

import pytest
from helpers import free_port

from helpers import wait_for

SERVICES = ["ingest", "tracking", "handpose", "learner", "controller", "recorder"]
TASK = "place_spoon_1"
BASE = "bikvil/base:bookworm"
PROJECT = "bikvile2e"
#: ingest's bearer token in the stack (every scope); the test sends it like any client
TOKEN = "e2e-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
FIGURES: dict[str, str] = {}
ROOT = Path(__file__).resolve().parents[2]


def load_compose_sdk():
    """deploy/compose_sdk.py as a module (deploy/ is not a package)."""
    spec = importlib.util.spec_from_file_location("bikvil_compose_sdk", ROOT / "deploy" / "compose_sdk.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod                    # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def service_available(name: str) -> bool:
    """A service can run once its adapter exists (``python -m bikvil_<name>``)."""
    return (ROOT / "services" / name / f"bikvil_{name}" / "__main__.py").is_file()


@pytest.fixture(scope="session")
def docker_client():
    """A Docker SDK client to a daemon that answers; the test is skipped (with the reason) otherwise."""
    try:
        import docker
    except ImportError:
        pytest.skip("the Docker SDK for Python (pip: docker) is not installed")
    try:
        client = docker.from_env(timeout=600)
        client.ping()
    except Exception as e:
        pytest.skip(f"no Docker daemon answers ({type(e).__name__}: {e}); deploy/ci-docker.sh starts one")
    yield client
    client.close()

pytestmark = [pytest.mark.docker, pytest.mark.slow, pytest.mark.timeout(3000),
              pytest.mark.skipif(os.environ.get("BIKVIL_E2E_DOCKER") == "0", reason="BIKVIL_E2E_DOCKER=0")]


def _figure(name: str, value: float, unit: str) -> None:
    FIGURES[name] = f"{value:.1f} {unit}"
    print(f"{name}: {value:.1f} {unit}", flush=True)


def _run(cmd: list[str], what: str) -> float:
    t0 = time.monotonic()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        pytest.fail(f"{what} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return time.monotonic() - t0


@pytest.fixture(scope="module")
def stack(docker_client, tmp_path_factory):
    """The stack up and healthy: {project, services, router, ingest_url, healthy_s, ...}; on a TLS bus the test's
    own sessions use the operator certificate cert-init made."""
    client = docker_client
    mp = pytest.MonkeyPatch()
    sdk = load_compose_sdk()
    try:
        client.images.get(BASE)
    except Exception:
        if not shutil.which("debootstrap"):
            pytest.skip(f"base image {BASE} missing and debootstrap not installed (run deploy/ci-docker.sh)")
        _figure("build_base_image", _run(["deploy/base/make-base-image.sh", BASE], "make-base-image"), "s")
    _figure("wheelhouse", _run(["deploy/wheelhouse.sh"], "make wheelhouse"), "s")

    services = ["router"] + [s for s in SERVICES if service_available(s)]
    router_port, ingest_port = free_port(), free_port()
    env = dict(os.environ, BASE_IMAGE=BASE, BIKVIL_HEARTBEAT_TIMEOUT="0.5",  # operator on a loaded CI host
               BIKVIL_ROUTER_PORT=str(router_port), BIKVIL_INGEST_TOKEN=TOKEN, BIKVIL_RECORD_FLUSH_S="0.5",
               BIKVIL_INGEST_HOST_PORT=str(ingest_port), BIKVIL_LOG_LEVEL="INFO")
    env.pop("BIKVIL_PUBLISH_ADDR", None)         # the default: loopback only
    env.pop("BIKVIL_PLANT", None)
    proj = sdk.Project.load(ROOT / "docker-compose.yml", PROJECT, env)
    proj.down(client, volumes=True)                 # leftovers of an interrupted run
    try:
        t0 = time.monotonic()
        builds = proj.up(client, services, build=True, log=lambda m: print(m, flush=True))
        for n, s in builds.items():
            _figure(f"build_image_{n}", s, "s")
        t_up = time.monotonic()
        healthy = proj.wait_healthy(client, services, timeout=300)
        _figure("stack_up_to_healthy", time.monotonic() - t_up, "s")
        _figure("stack_build_and_up", time.monotonic() - t0, "s")
        for n in services:
            img = client.images.get(proj.services[n].image)
            _figure(f"image_size_{n}", img.attrs["Size"] / 1e6, "MB")
        stack = {"project": proj, "services": services, "router": f"tcp/127.0.0.1:{router_port}",
                 "ingest_url": f"http://127.0.0.1:{ingest_port}", "healthy_s": healthy, "client": client,
                 "env": env, "sdk": sdk, "builds": builds}
        if "cert-init" in proj.services:      # a TLS bus: this test's sessions are the operator (its certificate)
            certs = tmp_path_factory.mktemp("certs")
            _copy_out(stack, "cert-init", "/certs-init/ca", certs)
            mp.setenv("BIKVIL_TLS_DIR", str(certs / "ca"))
            mp.setenv("BIKVIL_TLS_ROLE", "operator")
        yield stack
    finally:
        mp.undo()
        if os.environ.get("BIKVIL_E2E_KEEP") != "1":
            proj.down(client, volumes=True)


def test_stack_becomes_healthy(stack):
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    assert set(stack["healthy_s"]) == set(stack["services"])
    client, proj = stack["client"], stack["project"]
    for n in stack["services"]:
        c = client.containers.get(proj.container(n))
        assert c.attrs["HostConfig"]["RestartPolicy"]["Name"] == "unless-stopped", n
        assert c.attrs["State"]["Health"]["Status"] == "healthy", n
    # a separate Zenoh client on the host, through the published router port, sees every service's token
    bus = Bus("e2e-host", BusConfig(mode="client", connect=[stack["router"]]), announce=False)
    try:
        assert wait_for(lambda: set(stack["services"]) <= {s for s, _ in bus.alive()}, timeout=20), bus.alive()
    finally:
        bus.close()


#: image size budgets (MB as Docker reports them); the measured sizes are in deploy/README.md
IMAGE_BUDGET_MB = {"router": 260, "recorder": 360, "ingest": 950, "learner": 650, "controller": 1100,
                   "handpose": 1700, "tracking": 1700}
#: cold-build budgets (s) on the 2-core build machine (deploy/README.md lists the measured times); a build from the
#: cache takes seconds, so this catches a layout that rebuilds what it should not, not a slow machine
BUILD_BUDGET_S = {"router": 300, "recorder": 300, "ingest": 600, "learner": 900, "controller": 1200,
                  "handpose": 900, "tracking": 900}
#: what each image must import (its service and its heavy dependencies) ...
IMPORTS = {"router": ["zenoh", "msgspec", "bikvil_router"],
           "ingest": ["fastapi", "uvicorn", "cv2", "av", "bikvil_ingest.service"],
           "tracking": ["torch", "cv2", "sklearn", "scipy", "bikvil_tracking.service"],
           "handpose": ["mediapipe", "cv2", "scipy", "bikvil_handpose.core"],
           "learner": ["sklearn", "scipy", "matplotlib", "bikvil_learner.service", "bikvil_learner.render"],
           "controller": ["pinocchio", "mujoco", "qpsolvers", "daqp", "bikvil_controller.service",
                          "bikvil_controller.mujoco_plant"],
           "recorder": ["mcap", "lz4", "bikvil_recorder.recorder"]}
#: ... and what it must not carry (nothing of the service imports it)
ABSENT = {"router": ["numpy", "cv2"], "controller": ["mujoco.studio", "av", "OpenGL", "glfw", "cv2"],
          "recorder": ["cv2", "torch"], "learner": ["torch", "cv2"], "ingest": ["torch", "sklearn"],
          "handpose": ["torch"], "tracking": ["mediapipe"]}
PROBE = ("import importlib, json, sys\n"
         "def ok(m):\n"
         "    try:\n        importlib.import_module(m); return True\n"
         "    except Exception as e:\n        return repr(e)\n"
         "print(json.dumps({m: ok(m) for m in sys.argv[1:]}))")
#: what each service's memory limit is in docker-compose.yml (bytes)
_UNIT = {"m": 1 << 20, "g": 1 << 30}


def _exec(stack, service: str, cmd: list[str]) -> tuple[int, str]:
    c = stack["client"].containers.get(stack["project"].container(service))
    r = c.exec_run(cmd)
    return r.exit_code, r.output.decode(errors="replace")


def test_containers_are_hardened(stack):
    """Non-root, read-only root filesystem (only /data and /tmp writable), no capabilities, no-new-privileges,
    the compose memory limit, ports on loopback only."""
    import json

    client, proj = stack["client"], stack["project"]
    for n in stack["services"]:
        c = client.containers.get(proj.container(n))
        hc, spec = c.attrs["HostConfig"], proj.services[n].spec
        assert c.attrs["Config"]["User"] == "10001:10001", n
        assert hc["ReadonlyRootfs"] is True and hc["CapDrop"] == ["ALL"], n
        assert "no-new-privileges:true" in hc["SecurityOpt"], n
        lim = str(spec["mem_limit"])
        assert hc["Memory"] == int(lim[:-1]) * _UNIT[lim[-1]], f"{n}: memory limit {hc['Memory']}"
        for binding in (hc.get("PortBindings") or {}).values():
            assert all(b["HostIp"] == "127.0.0.1" for b in binding), f"{n}: published beyond loopback: {binding}"
        probe = ("id -u; grep CapEff /proc/self/status; "
                 "awk '$5 == \"/\" {split($6, o, \",\"); print \"root-\" o[1]}' /proc/self/mountinfo; "
                 "touch /tmp/x && echo tmp-rw; (touch /data/.w 2>/dev/null && rm /data/.w && echo data-rw) || echo data-ro")
        code, out = _exec(stack, n, ["sh", "-c", probe])
        lines = out.split()
        assert code == 0 and lines[0] == "10001", f"{n}: {out}"
        assert "0000000000000000" in out, f"{n}: capabilities left: {out}"
        assert "root-ro" in lines and "tmp-rw" in lines, f"{n}: {out}"
        wants_data = any(v.endswith(":/data") for v in spec.get("volumes", []))
        assert ("data-rw" in lines) == wants_data, f"{n}: /data writable {'data-rw' in lines}, volume {wants_data}"
    ports = {n: client.containers.get(proj.container(n)).attrs["HostConfig"]["PortBindings"] for n in ("router",)}
    print("port bindings:", json.dumps(ports))


def test_images_carry_what_their_service_imports_within_budget(stack):
    import json

    client, proj = stack["client"], stack["project"]
    for n in stack["services"]:
        mods = IMPORTS[n] + ABSENT.get(n, [])
        code, out = _exec(stack, n, ["python", "-c", PROBE] + mods)
        assert code == 0, f"{n}: {out}"
        got = json.loads(out.strip().splitlines()[-1])
        missing = {m: got[m] for m in IMPORTS[n] if got[m] is not True}
        assert not missing, f"{n} cannot import {missing}"
        extra = [m for m in ABSENT.get(n, []) if got[m] is True]
        assert not extra, f"{n} carries {extra}, which nothing of it imports"
        size = client.images.get(proj.services[n].image).attrs["Size"] / 1e6
        assert size <= IMAGE_BUDGET_MB[n], f"image {n}: {size:.0f} MB > budget {IMAGE_BUDGET_MB[n]} MB"
        took = stack["builds"].get(n, 0.0)
        assert took <= BUILD_BUDGET_S[n], f"image {n}: built in {took:.0f} s > budget {BUILD_BUDGET_S[n]} s"


def test_recorder_file_is_readable_while_it_records(stack, tmp_path):
    """The recorder's active file, copied out of the running container, reads up to its last chunk (the controller
    state it records at 50 Hz), and `bikvil export-foxglove` converts it."""
    if "recorder" not in stack["services"] or "controller" not in stack["services"]:
        pytest.skip("needs the recorder and the controller")
    from bikvil_recorder.mcapio import read

    found: list[Path] = []

    def active_records() -> bool:
        _copy_out(stack, "recorder", "/data/recordings", tmp_path / "copy")
        files = sorted((tmp_path / "copy" / "recordings").glob("*.mcap.active"))
        if files and any(r.key.startswith("bikvil/controller/") for r in read(files[-1])):
            found.append(files[-1])
        return bool(found)

    assert wait_for(active_records, timeout=60, interval=1.0), "no readable controller state in the active file"
    active = found[0]
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "export-foxglove", str(active), str(tmp_path / "f.mcap")],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "wrote" in r.stdout, r.stderr[-2000:]


def test_stack_with_mujoco_plant(stack):
    """BIKVIL_PLANT=mujoco reaches the controller: its state names the MuJoCo plant (then back to kinematic)."""
    if "controller" not in stack["services"]:
        pytest.skip("the controller adapter is not written yet")
    from bikvil_shared import topics
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    client, sdk = stack["client"], stack["sdk"]
    proj = sdk.Project.load(ROOT / "docker-compose.yml", PROJECT, dict(stack["env"], BIKVIL_PLANT="mujoco"))
    assert proj.services["controller"].spec["environment"]["BIKVIL_PLANT"] == "mujoco"
    states: list = []
    bus = Bus("e2e-plant", BusConfig(mode="client", connect=[stack["router"]]), announce=False)
    try:
        bus.subscribe(topics.CONTROLLER_STATE.all(), lambda k, m: states.append(m.plant))
        assert wait_for(lambda: "kinematic" in states, timeout=30), f"plants seen: {set(states)}"
        proj.up(client, ["controller"], build=False, deps=False)
        proj.wait_healthy(client, ["controller"], timeout=240)
        states.clear()
        assert wait_for(lambda: "mujoco" in states, timeout=60), f"plants seen: {set(states)}"
    finally:
        bus.close()
        stack["project"].up(client, ["controller"], build=False, deps=False)
        stack["project"].wait_healthy(client, ["controller"], timeout=240)


def _missing_for_pipeline() -> list[str]:
    need = [s for s in ("ingest", "tracking", "handpose", "learner") if not service_available(s)]
    if importlib.util.find_spec("bikvil_synth.cli") is None:
        need.append("`bikvil synth` (bikvil_synth.cli)")
    return need


@pytest.mark.long   # six 640×480 demos through mask-free perception in containers: most of an hour on 2 cores
def test_place_spoon_end_to_end(stack, tmp_path):
    """6 rendered place-spoon bundles (640×480) over HTTP → perception → model on bikvil/task/<task>/model
    (separate client) → controller by remote command succeeds; then 6 trajectory uploads of the same style →
    controller succeeds."""
    missing = _missing_for_pipeline()
    if missing:
        pytest.skip(f"pipeline parts not written yet: {', '.join(missing)}")
    import httpx

    from bikvil_shared import topics
    from bikvil_shared.bus import Bus
    from bikvil_shared.config import BusConfig

    from bikvil_cli.pipeline import make_bundles

    t0 = time.monotonic()
    bundles = make_bundles(TASK, 6, 0, tmp_path / "bundles", 640, 480)   # the main job's demos (seed 0)
    assert len(bundles) == 6, f"rendered {bundles}"
    _figure("e2e_synth_bundles", time.monotonic() - t0, "s")

    bus = Bus("e2e-operator", BusConfig(mode="client", connect=[stack["router"]]), announce=False)
    try:
        t0 = time.monotonic()
        ids = []
        for b in bundles:
            with b.open("rb") as f:
                r = httpx.post(f"{stack['ingest_url']}/v1/demos", data={"task": TASK}, headers=AUTH,
                               files={"file": (b.name, f)}, timeout=120)
            assert r.status_code == 201, f"upload of {b.name}: {r.status_code} {r.text}"
            ids.append(r.json()["id"])
        _figure("e2e_upload_6_bundles", time.monotonic() - t0, "s")
        # every demo goes through perception to the learner (or fails, with ingest's message saying why)
        url = stack["ingest_url"]
        assert len(set(ids)) == 6, _demo_states(stack, TASK)
        final = ("learned", "failed")
        assert wait_for(lambda: all(_stage(url, i) in final for i in ids), timeout=1500, interval=2.0), \
            f"demos still in the pipeline: {_demo_states(stack, TASK)}"
        failed = {i: _demo(url, i)["messages"][-1] for i in ids if _stage(url, i) == "failed"}
        learned = len(ids) - len(failed)
        _figure("e2e_bundles_learned", learned, "of 6")
        for i, msg in failed.items():     # every failure says why (e.g. a hand MediaPipe missed)
            assert msg and ("failed" in msg or "missing" in msg or "refused" in msg), msg
        assert learned >= 5, f"only {learned} of 6 demos made it through perception: {failed}"
        _figure("e2e_upload_to_all_learned", time.monotonic() - t0, "s")
        # the learner re-learns as demos arrive; a query of the model topic returns the model of every learned demo
        latest = _latest_model(bus, TASK, learned, timeout=120)
        assert latest, (f"no {learned}-demo task model on {topics.TASK_MODEL.key(task=TASK)} (latest "
                        f"{_model_query(bus, TASK)}; demos: {_demo_states(stack, TASK)})")
        assert latest.model.task == TASK and latest.model.objects
        _figure("e2e_upload_to_model", time.monotonic() - t0, "s")

        if not service_available("controller"):
            pytest.skip("model received; the controller adapter is not written yet")
        from bikvil_cli.newscene import perceive_http, snapshot
        from bikvil_shared.controller_client import ControllerClient
        from bikvil_synth.judge import judge_run

        op = ControllerClient(bus, operator="operator")
        # the new scene from the robot's head camera, perceived on POST /v1/scenes with the videos' model (its
        # keypoints on the perceived objects); the synthetic world's ground truth only judges
        snap, _, sd_new = snapshot(TASK, 0, tmp_path / "new_scene", 640, 480)
        scene_v = perceive_http(url, TASK, snap, TOKEN)
        assert {o.name for o in scene_v.objects} >= {"spoon", "plate"}, scene_v.objects
        op.load(task=TASK)
        op.set_scene(scene_v)
        final = op.run("start", timeout=300)
        ok, detail = judge_run(TASK, scene_v, op.run_states, sd_new)
        _figure("e2e_perceived_model_success", int(bool(ok)), f"({detail})")
        assert final.state == "done" and ok, f"reproduction from the videos' model: {final.state} {detail}"

        # pre-computed trajectories (the other upload kind) of the same task style → model → controller succeeds
        traj_task = TASK + "_traj"
        t0 = time.monotonic()
        out = tmp_path / "traj"
        r = subprocess.run([sys.executable, "-m", "bikvil_cli", "synth", TASK, "--demos", "6", "--out", str(out),
                            "--trajectories-only"], cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        from bikvil_shared import trajectory

        for f in sorted(out.glob("*.npz")):
            d = trajectory.load(f)
            d.task = traj_task                 # ingest checks that the file's task matches the form's
            trajectory.save(d, f)
            with f.open("rb") as fh:
                rr = httpx.post(f"{url}/v1/demos", data={"task": traj_task}, files={"file": (f.name, fh)}, headers=AUTH,
                                timeout=120)
            assert rr.status_code == 201, rr.text
        assert _latest_model(bus, traj_task, 6, timeout=300), \
            f"no 6-demo model of {traj_task}: latest {_model_query(bus, traj_task)}"
        scene = perceive_http(url, traj_task, snap, TOKEN)    # the same snapshot, with this task's model
        op.load(task=traj_task)
        op.set_scene(scene)
        final = op.run("start", timeout=300)
        _figure("e2e_controller_run", time.monotonic() - t0, "s")
        assert final.state == "done", f"controller ended {final.state}: {final.message}"
        ok, detail = judge_run(TASK, scene, op.run_states, sd_new)
        assert ok, f"reproduction judged unsuccessful: {detail}"
    finally:
        bus.close()


def _model_query(bus, task: str):
    """The learner's latest TaskModelUpdate of ``task`` by query (the model topic's queryable), None while it has
    none (its ErrorReply not_found) or does not answer."""
    from bikvil_proto.model import TaskModelUpdate
    from bikvil_shared import topics

    try:
        rep = bus.request(topics.TASK_MODEL.key(task=task), timeout=5.0)
    except (TimeoutError, RuntimeError):
        return None
    return rep if isinstance(rep, TaskModelUpdate) else None


def _latest_model(bus, task: str, n_demos: int, timeout: float):
    """Until the queried model of ``task`` holds at least ``n_demos`` demos: that model, or None after ``timeout``
    s. A query, not a subscription: nothing is missed while a fresh subscriber is not yet known to the router."""
    got: list = []

    def has() -> bool:
        m = _model_query(bus, task)
        if m is not None and m.model.n_demos >= n_demos:
            got.append(m)
        return bool(got)

    return got[-1] if wait_for(has, timeout=timeout, interval=1.0) else None


def _copy_out(stack, service: str, src: str, dst: Path) -> None:
    """Copy folder ``src`` out of ``service``'s container to ``dst`` (its last path part kept)."""
    import io
    import tarfile

    c = stack["client"].containers.get(stack["project"].container(service))
    stream, _ = c.get_archive(src)
    dst.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(b"".join(stream))) as tar:
        tar.extractall(dst, filter="data")


def _demo(url: str, demo_id: str) -> dict:
    import httpx

    return httpx.get(f"{url}/v1/demos/{demo_id}", headers=AUTH, timeout=10).json()


def _stage(url: str, demo_id: str) -> str:
    return _demo(url, demo_id).get("stage", "?")


def _demo_states(stack, task: str) -> str:
    import httpx

    try:
        return httpx.get(f"{stack['ingest_url']}/v1/tasks", headers=AUTH, timeout=5).text[:2000]
    except Exception as e:
        return f"(ingest unreachable: {e})"

