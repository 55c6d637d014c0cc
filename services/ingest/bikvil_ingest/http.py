"""The HTTP API of ingest (FastAPI; OpenAPI docs at ``/docs``).

Every endpoint except ``/healthz`` needs ``Authorization: Bearer <token>`` with a scope (:mod:`.auth`):
``read`` for the GET endpoints and the docs, ``upload`` for uploads and re-publishing. Every refusal is JSON
``{"error": code, "message": "...", "where": field/file}``; messages never name server paths. An upload is
read as it streams in (:mod:`.upload_body`): at most ``max_upload_bytes`` of it is ever held, at most
``max_concurrent_uploads`` are read at once (429 past that), a full disk is a 507 with nothing stored.
"""
from __future__ import annotations

import logging

import msgspec
from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from .auth import bearer, require
from .errors import IngestError
from .service import IngestService
from .upload_body import read_form

log = logging.getLogger("bikvil.ingest.http")

UPLOAD_BODY = {"requestBody": {"content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["task", "file"],
    "properties": {"task": {"type": "string"}, "file": {"type": "string", "format": "binary"}}}}}}}
BEARER = {"components": {"securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}}},
          "security": [{"bearer": []}]}


class UploadSlots:
    """At most ``n`` uploads read at once (the event loop is single-threaded: a plain counter suffices)."""

    def __init__(self, n: int):
        self.n, self.busy = n, 0

    def __enter__(self) -> "UploadSlots":
        if self.busy >= self.n:
            raise IngestError(429, "busy", f"{self.n} uploads are already being received; try again shortly",
                              "file")
        self.busy += 1
        return self

    def __exit__(self, *exc) -> None:
        self.busy -= 1


def create_app(svc: IngestService) -> FastAPI:
    app = FastAPI(title="bikvil ingest", version="1", docs_url=None, redoc_url=None, openapi_url=None,
                  description="Upload RGB-D demo bundles or trajectory .npz files; follow them through perception "
                              "to the learned task model. Every endpoint but /healthz needs "
                              "'Authorization: Bearer <token>'.")
    app.state.auth = svc.auth
    slots = app.state.upload_slots = UploadSlots(svc.settings.max_concurrent_uploads)
    read, upload_scope = [Depends(require("read"))], [Depends(require("upload"))]

    @app.exception_handler(IngestError)
    async def _ingest_error(request: Request, e: IngestError):
        headers = {"WWW-Authenticate": "Bearer"} if e.status == 401 else \
            {"Retry-After": "1"} if e.status == 429 else None
        if e.status in (401, 403, 507):
            log.warning("%s %s refused (%d %s): %s", request.method, request.url.path, e.status, e.code, e.message)
        return JSONResponse(status_code=e.status, content=e.to_json(), headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, e: RequestValidationError):
        errs = e.errors()
        parts = []
        for err in errs:
            loc = [str(x) for x in err.get("loc", ()) if x not in ("body", "query", "path")]
            parts.append(f"{'.'.join(loc) or 'request'}: {err.get('msg', 'invalid')}")
        field = ".".join(str(x) for x in errs[0].get("loc", ())[1:]) if errs else ""
        return JSONResponse(status_code=422, content={"error": "bad_request", "message": "; ".join(parts),
                                                      "where": field})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, e: StarletteHTTPException):
        return JSONResponse(status_code=e.status_code, content={"error": "http", "message": str(e.detail)})

    @app.exception_handler(Exception)
    async def _internal(request: Request, e: Exception):
        log.exception("internal error on %s", request.url.path)   # the details stay in the server's log
        return JSONResponse(status_code=500, content={"error": "internal", "message": f"internal error "
                            f"({type(e).__name__}); the server's log has the details"})

    @app.get("/healthz", summary="Liveness and counts (no token needed)")
    def healthz():
        return {"ok": True, "demos": len(svc.store.demos), "tasks": len(svc.store.tasks()),
                "bus": svc.bus is not None, "queued": svc.queued()}

    @app.get("/openapi.json", include_in_schema=False, dependencies=read)
    def openapi():
        return JSONResponse(dict(app.openapi(), **BEARER))

    @app.get("/docs", include_in_schema=False, dependencies=read)
    def docs():
        return get_swagger_ui_html(openapi_url="/openapi.json", title="bikvil ingest")

    @app.post("/v1/demos", status_code=201, summary="Upload a demo bundle zip or a trajectory .npz",
              openapi_extra=UPLOAD_BODY, dependencies=upload_scope)
    async def upload(request: Request):
        s = svc.settings
        with slots:
            form = await read_form(request.headers.get("content-type", ""), request.headers.get("content-length"),
                                   request.stream(), s.max_upload_bytes, s.max_form_extra_bytes)
            task = form.fields.get("task")
            if form.filename is None:
                raise IngestError(422, "missing_field", "missing form field 'file' (the bundle zip or trajectory "
                                  ".npz)", "file")
            if form.file_field != "file":
                raise IngestError(400, "bad_request", f"the file must be sent as form field 'file', not "
                                  f"{form.file_field!r}", "file")
            if task is None:
                raise IngestError(422, "missing_field", "missing form field 'task'", "task")
            token = bearer(request.headers.get("authorization"))
            rec, dup = await run_in_threadpool(svc.upload, task, form.filename or "upload", bytes(form.data), token,
                                              form.fields)
        body = {"id": rec.id, "task": rec.task, "sha256": rec.sha256, "kind": rec.kind, "stage": rec.stage,
                "duplicate": dup, "url": f"/v1/demos/{rec.id}"}
        return JSONResponse(status_code=200 if dup else 201, content=body)

    @app.get("/v1/demos/{demo_id}", summary="A demo's status through the pipeline", dependencies=read)
    def demo(demo_id: str):
        return svc.demo_json(demo_id)

    @app.post("/v1/demos/{demo_id}/republish", summary="Send a demo through perception (or to the learner) again",
              dependencies=upload_scope)
    def republish(demo_id: str):
        rec = svc.republish(demo_id)
        return {"id": rec.id, "stage": rec.stage, "queued": True}

    @app.get("/v1/tasks", summary="Tasks with their demos", dependencies=read)
    def tasks():
        return svc.tasks_json()

    @app.get("/v1/tasks/{task}/model", summary="The latest task model from the learner", dependencies=read)
    def model(task: str):
        try:
            m = svc.model(task)
        except ValueError as e:
            raise IngestError(400, "bad_task", str(e), "task")
        if m is None:
            raise IngestError(404, "no_model", f"no model for task {task!r} yet (the learner publishes one once "
                              "the task's demos are in)", "task")
        return JSONResponse(content=msgspec.to_builtins(m))

    from .console import include as include_console
    include_console(app, svc)
    from .scenes_http import router as scenes_router
    app.include_router(scenes_router(svc))
    from .metrics_http import metrics_router
    app.include_router(metrics_router(svc))
    return app
