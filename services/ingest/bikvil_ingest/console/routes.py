"""HTTP routes of the web console (an APIRouter included by ``create_app``).

| route | scope | what |
|---|---|---|
| ``GET /``, ``GET /console/{file}`` | none | the page and its static assets (no data in them) |
| ``GET /v1/console/config`` | read | the default robot and operator |
| ``GET /v1/console/events`` | read | server-sent events (:mod:`.hub`), first a ``hello`` with the current states |
| ``GET /v1/console/tasks/{task}/graph.svg`` | read | the learner's HMSR graph picture (``bikvil/task/<task>/graph``) |
| ``GET /v1/console/tasks/{task}/revisions`` | read | model revisions with their diffs |
| ``GET /v1/console/robot`` | read | the robot's links with their meshes (URDF of the ``armar`` package) |
| ``GET /v1/console/robot/meshes/{file}`` | read | a collision mesh (STL/OBJ) of the robot |
| ``POST /v1/console/controller/{robot}/command`` | operate | {op, task?, scene?} → the controller's Ack / ErrorReply |
| ``POST /v1/console/controller/{robot}/heartbeat`` | operate | renew the heartbeat lease; ``{"stop": true}`` ends it |

Uploads use ``POST /v1/demos`` (upload scope), demos and models ``GET /v1/tasks``, ``/v1/tasks/{task}/model``.
"""
from __future__ import annotations

import asyncio
import json
import mimetypes
import re
from pathlib import Path

import msgspec
from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from bikvil_proto import Ack, ErrorReply
from bikvil_proto.codec import DecodeError
from bikvil_proto.controller import Command, Scene
from bikvil_proto.model import ModelGraph
from bikvil_shared import topics, urdf
from bikvil_shared.foxglove import robot_model

from ..auth import require
from ..errors import IngestError
from .hub import Hub, controller_key

STATIC = Path(__file__).parent / "static"
#: commands the console sends (``reset`` once the controller has it; the controller answers what it refuses)
OPS = ("load", "set_scene", "start", "pause", "resume", "stop", "estop", "reset", "status")
MAX_COMMAND_BYTES = 64 << 20   #: largest command body (a scene with many keypoints), bytes
_FILE = re.compile(r"^[A-Za-z0-9_.\-/]{1,200}$")
_MESH = re.compile(r"^[A-Za-z0-9_.\-]{1,100}\.(stl|obj)$")


def _static(path: str) -> Path:
    """A file under the static folder; 404 for anything else (no ``..``, no hidden files)."""
    if not _FILE.match(path) or any(p in ("", ".", "..") or p.startswith(".") for p in path.split("/")):
        raise IngestError(404, "not_found", f"no console file {path!r}", "path")
    f = (STATIC / path).resolve()
    if STATIC.resolve() not in f.parents or not f.is_file():
        raise IngestError(404, "not_found", f"no console file {path!r}", "path")
    return f


def robot_json() -> dict:
    """Links of the robot with their collision meshes (URLs under ``/v1/console/robot/meshes``) and origins."""
    robot, _ = robot_model()
    links = {}
    for link, meshes in robot.collisions.items():
        links[link] = [{"url": f"/v1/console/robot/meshes/{Path(m.mesh).name}",
                        "origin": [float(v) for v in m.origin.ravel()], "scale": list(m.scale)} for m in meshes]
    return {"name": robot.name, "root": robot.root, "links": links}


def mesh_file(name: str) -> Path:
    robot, _ = robot_model()
    known = {Path(m.mesh).name: m.mesh for ms in robot.collisions.values() for m in ms}
    if not _MESH.match(name) or name not in known:
        raise IngestError(404, "not_found", f"no robot mesh {name!r}", "file")
    f = urdf.armar_package_root() / known[name].removeprefix("package://armar/")
    if not f.is_file():
        raise IngestError(404, "not_found", f"robot mesh {name!r} is missing from the armar package", "file")
    return f


def command_from(body: dict, operator: str) -> Command:
    """A Command from the page's JSON ``{op, task?, scene?}``; IngestError 400 naming the bad field."""
    if not isinstance(body, dict):
        raise IngestError(400, "bad_request", "the body must be a JSON object {op, task?, scene?}", "body")
    op = body.get("op")
    if op not in OPS:
        raise IngestError(400, "bad_op", f"op must be one of {', '.join(OPS)}, not {op!r}", "op")
    task = body.get("task") or ""
    if task:
        try:
            topics.check_name("task", task)
        except ValueError as e:
            raise IngestError(400, "bad_task", str(e), "task")
    scene = None
    if op == "set_scene":
        if body.get("scene") is None:
            raise IngestError(422, "missing_field", "set_scene needs a scene (controller.scene.v1 JSON)", "scene")
        try:
            scene = msgspec.convert(body["scene"], Scene, strict=False)
        except msgspec.ValidationError as e:
            raise IngestError(400, "bad_scene", f"the scene is not a valid controller.scene.v1: {e}", "scene")
    elif op == "load" and not task:
        raise IngestError(422, "missing_field", "load needs a task", "task")
    return Command(op=op, task=task, scene=scene)   # the operator travels in the key (controller.command.v2)


def console_router(hub: Hub) -> APIRouter:
    r = APIRouter()
    read, operate = Depends(require("read")), Depends(require("operate"))

    @r.get("/", include_in_schema=False)
    def index():
        return FileResponse(_static("index.html"), media_type="text/html")

    @r.get("/console/{path:path}", include_in_schema=False)
    def static(path: str):
        f = _static(path)
        return FileResponse(f, media_type=mimetypes.guess_type(f.name)[0] or "application/octet-stream",
                            headers={"Cache-Control": "no-cache"})

    @r.get("/v1/console/config", dependencies=[read], summary="The console's defaults")
    def config():
        return {"robot": hub.s.robot, "operator": hub.s.operator, "heartbeat_lease_s": hub.s.heartbeat_lease_s}

    @r.get("/v1/console/events", dependencies=[read], summary="Live events (server-sent events)")
    async def events(request: Request):
        q = hub.attach()

        async def stream():
            try:
                yield f"data: {json.dumps({'kind': 'hello', 'states': hub.states})}\n\n"
                while True:
                    if await request.is_disconnected():
                        return
                    try:
                        data = await asyncio.wait_for(q.get(), timeout=5.0)
                    except asyncio.TimeoutError:
                        yield ": keep-alive\n\n"
                        continue
                    yield f"data: {data}\n\n"
            finally:
                hub.detach(q)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})

    @r.get("/v1/console/tasks/{task}/graph.svg", dependencies=[read], summary="The HMSR graph picture (SVG)")
    async def graph(task: str):
        _task(task)
        if hub.bus is None:
            raise IngestError(503, "no_bus", "ingest runs without a bus; no learner to ask", "task")
        try:
            g = await run_in_threadpool(hub.bus.request, topics.TASK_GRAPH.key(task=task), None,
                                        ModelGraph | ErrorReply, hub.s.graph_timeout_s)
        except TimeoutError:
            raise IngestError(504, "timeout", f"the learner did not answer for {task!r} within "
                              f"{hub.s.graph_timeout_s} s", "task")
        except (RuntimeError, DecodeError) as e:
            raise IngestError(502, "bad_reply", f"the learner's graph reply for {task!r} failed: {e}", "task")
        if isinstance(g, ErrorReply):
            raise IngestError(404, g.code, g.message, "task")
        return Response(g.svg, media_type="image/svg+xml", headers={"X-Revision": str(g.revision)})

    @r.get("/v1/console/tasks/{task}/revisions", dependencies=[read], summary="Model revisions with diffs")
    def revisions(task: str):
        return list(hub.revisions(_task(task)))

    @r.get("/v1/console/robot", dependencies=[read], summary="The robot's links and meshes")
    def robot():
        return robot_json()

    @r.get("/v1/console/robot/meshes/{name}", dependencies=[read], include_in_schema=False)
    def mesh(name: str):
        return FileResponse(mesh_file(name), media_type="application/octet-stream",
                            headers={"Cache-Control": "max-age=3600"})

    @r.post("/v1/console/controller/{robot}/command", dependencies=[operate], summary="Send a controller command")
    async def command(robot: str, request: Request):
        _robot(robot)
        cmd = command_from(await _json(request), hub.s.operator)
        if hub.bus is None:
            raise IngestError(503, "no_bus", "ingest runs without a bus; no controller to command", "robot")
        if cmd.op in ("start", "resume"):
            hub.renew(robot)      # the heartbeat must be live before the controller accepts these
        try:
            reply = await run_in_threadpool(hub.bus.request, controller_key(topics.CONTROLLER_CMD, robot,
                                                                            hub.s.operator),
                                            cmd, Ack | ErrorReply, hub.s.command_timeout_s)
        except TimeoutError:
            raise IngestError(504, "timeout", f"no controller {robot!r} answered within {hub.s.command_timeout_s} s "
                              "(is it running?)", "robot")
        except (RuntimeError, DecodeError) as e:
            raise IngestError(502, "bad_reply", f"the controller's reply failed: {e}", "robot")
        if isinstance(reply, ErrorReply):
            return JSONResponse(status_code=409, content={"error": reply.code, "message": reply.message,
                                                          "where": "op"})
        return {"ok": True, "message": reply.message, "detail": msgspec.to_builtins(reply.detail)}

    @r.post("/v1/console/controller/{robot}/heartbeat", dependencies=[operate], summary="Renew the heartbeat")
    async def heartbeat(robot: str, request: Request):
        _robot(robot)
        body = await _json(request, empty_ok=True)
        if isinstance(body, dict) and body.get("stop") is True:
            hub.release(robot)
            return {"ok": True, "lease_s": 0.0}
        hub.renew(robot)
        return {"ok": True, "lease_s": hub.s.heartbeat_lease_s}

    return r


def _task(task: str) -> str:
    try:
        return topics.check_name("task", task)
    except ValueError as e:
        raise IngestError(400, "bad_task", str(e), "task")


def _robot(robot: str) -> str:
    try:
        return topics.check_name("robot", robot)
    except ValueError as e:
        raise IngestError(400, "bad_robot", str(e), "robot")


async def _json(request: Request, empty_ok: bool = False):
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > MAX_COMMAND_BYTES:
        raise IngestError(413, "too_large", f"the body ({declared} bytes) exceeds {MAX_COMMAND_BYTES} bytes", "body")
    raw = bytearray()
    async for chunk in request.stream():
        raw.extend(chunk)
        if len(raw) > MAX_COMMAND_BYTES:
            raise IngestError(413, "too_large", f"the body exceeds {MAX_COMMAND_BYTES} bytes", "body")
    if not raw and empty_ok:
        return {}
    try:
        return json.loads(raw)
    except ValueError as e:
        raise IngestError(400, "bad_json", f"the body is not JSON: {e}", "body")
