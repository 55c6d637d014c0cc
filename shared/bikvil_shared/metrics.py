"""Counters and stage latencies of one service instance: a status query on the bus and Prometheus text.

    m = Metrics("ingest", "ingest-1")
    m.count("retries", stage="learner")          # counts["retries"] and counts["retries.learner"]
    m.observe("learner", 0.8)                    # a stage took 0.8 s (monotonic clock)
    m.serve(bus)                                 # answers bikvil/status/ingest/ingest-1 with a ServiceStatus
    m.prometheus()                               # text exposition format 0.0.4 (ingest's GET /metrics)

``rejected`` is read from :attr:`Bus.rejected` (bad payloads the bus refused) when a bus is attached. Nothing here
blocks or does I/O but :meth:`serve`'s queryable.
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Any

from bikvil_proto.common import Header, ServiceStatus

from . import topics


class Metrics:
    """Thread-safe counts (non-negative integers) and latency sums (seconds) of one service instance."""

    def __init__(self, service: str, instance: str, bus: Any = None):
        self.service, self.instance, self.bus = service, instance, bus
        self._counts: Counter[str] = Counter()
        self._lat: dict[str, list[float]] = {}      # stage -> [count, sum, max]
        self._lock = threading.Lock()
        self._t0 = time.monotonic()

    def count(self, what: str, n: int = 1, stage: str = "") -> None:
        """Add ``n`` to ``what`` (and to ``what.stage`` when a stage is given)."""
        with self._lock:
            self._counts[what] += n
            if stage:
                self._counts[f"{what}.{stage}"] += n

    def observe(self, stage: str, seconds: float) -> None:
        """One run of ``stage`` took ``seconds``."""
        s = max(0.0, float(seconds))
        with self._lock:
            c = self._lat.setdefault(stage, [0, 0.0, 0.0])
            c[0] += 1
            c[1] += s
            c[2] = max(c[2], s)

    def status(self) -> ServiceStatus:
        with self._lock:
            counts = dict(self._counts)
            lat = {k: {"count": float(v[0]), "sum": v[1], "max": v[2]} for k, v in self._lat.items()}
        rejected = getattr(self.bus, "rejected", None)
        counts["rejected"] = counts.get("rejected", 0) + (sum(rejected.values()) if rejected else 0)
        counts.setdefault("retries", 0)
        counts.setdefault("failures", 0)
        return ServiceStatus(service=self.service, instance=self.instance, uptime_s=time.monotonic() - self._t0,
                             counts=counts, latency_s=lat, header=Header(source=self.instance))

    def serve(self, bus: Any) -> None:
        """Answer ``bikvil/status/<service>/<instance>`` queries (no payload) with :meth:`status`."""
        self.bus = bus
        bus.queryable(topics.SERVICE_STATUS.key(component=self.service, instance=self.instance),
                      lambda key, req: self.status())

    def prometheus(self) -> str:
        """The status as Prometheus text: ``bikvil_<count>_total{service,instance[,stage]}`` counters and
        ``bikvil_stage_seconds`` summaries (``_count``, ``_sum``) plus ``bikvil_stage_seconds_max``."""
        return prometheus_text([self.status()])


def observe_stages(bus: Any, timings: dict[str, float]) -> None:
    """Each ``stage → seconds`` of one job into the bus's metrics (the service's stage latencies), when the bus
    has them (``bikvil_shared.service.run`` attaches one)."""
    m = getattr(bus, "metrics", None)
    if m is not None:
        for stage, seconds in timings.items():
            m.observe(stage, seconds)


def _label(v: str) -> str:
    return v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


def prometheus_text(statuses: list[ServiceStatus]) -> str:
    """Prometheus text exposition (format 0.0.4) of one or more service statuses."""
    counters: dict[str, list[str]] = {}
    lines_lat: list[str] = []
    for st in statuses:
        base = f'service="{_label(st.service)}",instance="{_label(st.instance)}"'
        for name, v in sorted(st.counts.items()):
            what, _, stage = name.partition(".")
            metric = "bikvil_" + "".join(ch if ch.isalnum() else "_" for ch in what) + "_total"
            labels = base + (f',stage="{_label(stage)}"' if stage else "")
            counters.setdefault(metric, []).append(f"{metric}{{{labels}}} {int(v)}")
        for stage, d in sorted(st.latency_s.items()):
            labels = base + f',stage="{_label(stage)}"'
            lines_lat += [f"bikvil_stage_seconds_count{{{labels}}} {int(d.get('count', 0))}",
                          f"bikvil_stage_seconds_sum{{{labels}}} {d.get('sum', 0.0):.6f}",
                          f"bikvil_stage_seconds_max{{{labels}}} {d.get('max', 0.0):.6f}"]
    out: list[str] = []
    for metric, rows in sorted(counters.items()):
        out += [f"# TYPE {metric} counter", *rows]
    if lines_lat:
        out += ["# TYPE bikvil_stage_seconds summary",
                *[x for x in lines_lat if "_max{" not in x],
                "# TYPE bikvil_stage_seconds_max gauge",
                *[x for x in lines_lat if "_max{" in x]]
    return "\n".join(out) + "\n"
