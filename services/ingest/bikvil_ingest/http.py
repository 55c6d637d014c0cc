"""The HTTP API of ingest (FastAPI; OpenAPI docs at ``/docs``).

Every refusal is a 4xx with JSON ``{"error": code, "message": "...", "where": field/file}``.
"""
from __future__ import annotations

import logging

import msgspec
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from .errors import IngestError
from .service import IngestService

log = logging.getLogger("bikvil.ingest.http")

#: read uploads in pieces of this size (so an oversized upload is refused without holding it all)
CHUNK = 1 << 20


def _bearer(request: Request) -> str | None:
    h = request.headers.get("authorization", "")
    if not h:
        return None
    scheme, _, value = h.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else h.strip()


def create_app(svc: IngestService) -> FastAPI:
    app = FastAPI(title="bikvil ingest", version="1",
                  description="Upload RGB-D demo bundles or trajectory .npz files; follow them through perception "
                              "to the learned task model.")

    @app.exception_handler(IngestError)
    async def _ingest_error(request: Request, e: IngestError):
        return JSONResponse(status_code=e.status, content=e.to_json())

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, e: RequestValidationError):
        errs = e.errors()
        parts = []
        for err in errs:
            loc = [str(x) for x in err.get("loc", ()) if x not in ("body", "query", "path")]
            parts.append(f"{'.'.join(loc) or 'request'}: {err.get('msg', 'invalid')}")
        field = ".".join(str(x) for x in errs[0].get("loc", ())[1:]) if errs else ""
        missing = [p for p, err in zip(parts, errs) if err.get("type") == "missing"]
        msg = ("missing form field " + ", ".join(repr(p.split(":")[0]) for p in missing)) if missing \
            else "; ".join(parts)
        return JSONResponse(status_code=422, content={"error": "bad_request", "message": msg, "where": field})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, e: StarletteHTTPException):
        return JSONResponse(status_code=e.status_code, content={"error": "http", "message": str(e.detail)})

    @app.exception_handler(Exception)
    async def _internal(request: Request, e: Exception):
        log.exception("internal error on %s", request.url.path)
        return JSONResponse(status_code=500, content={"error": "internal", "message": f"{type(e).__name__}: {e}"})

    @app.get("/healthz", summary="Liveness and counts")
    def healthz():
        return {"ok": True, "demos": len(svc.store.demos), "tasks": len(svc.store.tasks()),
                "bus": svc.bus is not None, "queued": svc.queued()}

    @app.post("/v1/demos", status_code=201, summary="Upload a demo bundle zip or a trajectory .npz",
              openapi_extra={"requestBody": {"content": {"multipart/form-data": {"schema": {
                  "type": "object", "required": ["task", "file"],
                  "properties": {"task": {"type": "string"}, "file": {"type": "string", "format": "binary"}}}}}}})
    async def upload(request: Request):
        token = _bearer(request)
        svc_check = svc.settings
        if svc_check.token:  # refuse before reading a large body
            from .validate import check_token
            check_token(svc_check, token)
        declared = request.headers.get("content-length", "")
        if declared.isdigit() and int(declared) > svc.settings.max_upload_bytes + (1 << 16):
            raise IngestError(413, "too_large", f"the upload ({declared} bytes) exceeds the limit of "
                              f"{svc.settings.max_upload_bytes} bytes", "file")
        try:
            form = await request.form(max_files=1, max_fields=10, max_part_size=1 << 20)
        except Exception as e:  # malformed multipart bodies
            raise IngestError(400, "bad_request", f"the body is not a valid multipart form ({e})", "body")
        task = form.get("task")
        up = form.get("file")
        if up is None or isinstance(up, str):
            missing = "file" if up is None else None
            raise IngestError(422 if missing else 400, "missing_field" if missing else "bad_request",
                              "missing form field 'file' (the bundle zip or trajectory .npz)" if missing
                              else "form field 'file' must be a file upload, not text", "file")
        if task is None:
            raise IngestError(422, "missing_field", "missing form field 'task'", "task")
        if not isinstance(task, str):
            raise IngestError(400, "bad_request", "form field 'task' must be text", "task")
        limit = svc.settings.max_upload_bytes
        buf = bytearray()
        while True:
            chunk = await up.read(CHUNK)
            if not chunk:
                break
            buf.extend(chunk)
            if len(buf) > limit:
                raise IngestError(413, "too_large", f"{up.filename}: larger than the limit of {limit} bytes", "file")
        await form.close()
        from starlette.concurrency import run_in_threadpool
        rec, dup = await run_in_threadpool(svc.upload, task, up.filename or "upload", bytes(buf), token)
        body = {"id": rec.id, "task": rec.task, "sha256": rec.sha256, "kind": rec.kind, "stage": rec.stage,
                "duplicate": dup, "url": f"/v1/demos/{rec.id}"}
        return JSONResponse(status_code=200 if dup else 201, content=body)

    @app.get("/v1/demos/{demo_id}", summary="A demo's status through the pipeline")
    def demo(demo_id: str):
        return svc.demo_json(demo_id)

    @app.post("/v1/demos/{demo_id}/republish", summary="Send a demo through perception (or to the learner) again")
    def republish(demo_id: str, request: Request):
        from .validate import check_token
        check_token(svc.settings, _bearer(request))
        rec = svc.republish(demo_id)
        return {"id": rec.id, "stage": rec.stage, "queued": True}

    @app.get("/v1/tasks", summary="Tasks with their demos")
    def tasks():
        return svc.tasks_json()

    @app.get("/v1/tasks/{task}/model", summary="The latest task model from the learner")
    def model(task: str):
        try:
            m = svc.model(task)
        except ValueError as e:
            raise IngestError(400, "bad_task", str(e), "task")
        if m is None:
            raise IngestError(404, "no_model", f"no model for task {task!r} yet (the learner publishes one once "
                              "the task's demos are in)", "task")
        return JSONResponse(content=msgspec.to_builtins(m))

    return app
