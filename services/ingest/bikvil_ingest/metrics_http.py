"""``GET /metrics``: the pipeline's counters and stage latencies as Prometheus text (an APIRouter mounted by
``create_app``; needs the ``read`` scope).

Ingest's own :class:`~bikvil_shared.metrics.Metrics` (retries, failures, rejected bus messages, the ``frames``,
``perception`` and ``learner_handover`` latencies), the number of demos per stage (``bikvil_demos``), and the status
of every other service that answers ``bikvil/status/*/*`` within ``METRICS_QUERY_S`` seconds.
"""
from __future__ import annotations

from collections import Counter

from fastapi import APIRouter, Depends, Request
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool

from bikvil_proto.common import ServiceStatus
from bikvil_shared import topics
from bikvil_shared.metrics import prometheus_text

from .auth import require
from .store import STAGES

#: seconds to wait for the other services' status replies
METRICS_QUERY_S = 1.0


def pipeline_text(svc) -> str:
    """Prometheus text of ingest, its demos per stage and every service answering the status query."""
    statuses = [svc.metrics.status()]
    if svc.bus is not None:
        try:
            others = svc.bus.request_all(topics.SERVICE_STATUS.all(), timeout=METRICS_QUERY_S)
        except Exception:  # noqa: BLE001 - the bus being down must not break /metrics
            others = []
        statuses += [s for s in others if isinstance(s, ServiceStatus) and s.instance != svc.metrics.instance]
    per_stage = Counter(r.stage for r in list(svc.store.demos.values()))
    lines = ["# TYPE bikvil_demos gauge"] + [f'bikvil_demos{{stage="{s}"}} {per_stage.get(s, 0)}' for s in STAGES]
    return prometheus_text(statuses) + "\n".join(lines) + "\n"


def metrics_router(svc) -> APIRouter:
    r = APIRouter()

    @r.get("/metrics", response_class=PlainTextResponse, dependencies=[Depends(require("read"))],
           summary="the pipeline's counters and stage latencies (Prometheus text format 0.0.4)")
    async def metrics(request: Request) -> PlainTextResponse:
        text = await run_in_threadpool(pipeline_text, svc)
        return PlainTextResponse(text, media_type="text/plain; version=0.0.4")

    return r
