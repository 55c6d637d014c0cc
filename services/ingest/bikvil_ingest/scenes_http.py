"""``POST /v1/scenes``: perceive a new scene from one RGB-D snapshot (an APIRouter mounted by ``create_app``).

Multipart form: ``task``, and either ``file`` (a one-frame demo bundle zip whose camera.json adds
``base_from_camera``) or ``rgb`` + ``depth`` (16-bit PNG) + ``camera`` (camera.json). Ingest turns it into a
``SceneRequest`` (:mod:`bikvil_shared.snapshot`) and asks scene perception on the bus
(``topics.SCENE_PERCEIVE``, answered by tracking); the answer is the ``controller.Scene`` as JSON (poses in the
robot base frame). Refusals: 4xx with ``{"error", "message", "where"}`` — 422 for a snapshot without depth, a
bad camera.json or an object of the task not found in the snapshot; 503 when no scene perception answers.
Needs the ``operate`` scope.
"""
from __future__ import annotations

import msgspec
from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from bikvil_proto import ErrorReply
from bikvil_shared import topics
from bikvil_shared.snapshot import SnapshotError, from_bundle, from_images

from .auth import require
from .errors import IngestError

#: seconds to wait for scene perception's answer (it registers every object onto every cluster: a few s)
SCENE_TIMEOUT_S = 120.0
#: largest snapshot upload (bytes): one frame
MAX_SNAPSHOT_BYTES = 64 << 20

SCENE_BODY = {"requestBody": {"content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["task"],
    "properties": {"task": {"type": "string"},
                   "file": {"type": "string", "format": "binary", "description": "one-frame bundle zip"},
                   "rgb": {"type": "string", "format": "binary"},
                   "depth": {"type": "string", "format": "binary", "description": "16-bit PNG"},
                   "camera": {"type": "string", "format": "binary", "description": "camera.json"}}}}}}}


async def _bytes(form, name: str) -> bytes | None:
    v = form.get(name)
    if v is None:
        return None
    if isinstance(v, str):
        raise IngestError(400, "bad_request", f"form field {name!r} must be a file upload", name)
    data = await v.read(MAX_SNAPSHOT_BYTES + 1)
    if len(data) > MAX_SNAPSHOT_BYTES:
        raise IngestError(413, "too_large", f"{name}: larger than {MAX_SNAPSHOT_BYTES} bytes", name)
    return data


def router(svc) -> APIRouter:
    r = APIRouter()

    @r.post("/v1/scenes", summary="Perceive a new scene from one RGB-D snapshot → the task's Scene",
            openapi_extra=SCENE_BODY, dependencies=[Depends(require("operate"))])
    async def scenes(request: Request):
        try:
            form = await request.form(max_files=4, max_fields=4, max_part_size=MAX_SNAPSHOT_BYTES)
        except Exception as e:  # malformed multipart bodies
            raise IngestError(400, "bad_request", f"the body is not a valid multipart form ({e})", "body")
        task = form.get("task")
        if not isinstance(task, str):
            raise IngestError(422, "missing_field", "missing form field 'task' (text)", "task")
        try:
            bundle = await _bytes(form, "file")
            if bundle is not None:
                req = await run_in_threadpool(from_bundle, task, bundle)
            else:
                rgb, depth, cam = (await _bytes(form, "rgb"), await _bytes(form, "depth"),
                                   await _bytes(form, "camera"))
                if rgb is None or cam is None:
                    raise IngestError(422, "missing_field", "give 'file' (a one-frame bundle) or 'rgb', 'depth' "
                                      "and 'camera' (camera.json with base_from_camera)", "file")
                req = await run_in_threadpool(from_images, task, rgb, depth, cam)
        except SnapshotError as e:
            raise IngestError(422, "bad_snapshot", str(e), e.where) from None
        finally:
            await form.close()
        if svc.bus is None:
            raise IngestError(503, "no_bus", "ingest runs without a bus: scene perception cannot be reached", "")
        try:
            rep = await run_in_threadpool(svc.bus.request, topics.SCENE_PERCEIVE.key(task=task), req,
                                          None, SCENE_TIMEOUT_S)
        except TimeoutError:
            raise IngestError(503, "no_scene_perception", f"no answer from scene perception within "
                              f"{SCENE_TIMEOUT_S:.0f} s (is tracking running?)", "") from None
        if isinstance(rep, ErrorReply):
            raise IngestError(422 if rep.code in ("refused", "bad_request") else 502, "scene_refused",
                              rep.message, "file")
        return JSONResponse(content=msgspec.to_builtins(rep))

    return r
