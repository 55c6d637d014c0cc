"""The main job's steps (``bikvil main-job``, :mod:`.mainjob`): the whole pipeline on the embedded default, end to end.

synthetic demos (rendered RGB-D bundles) → HTTP upload to ingest → tracking + handpose → learner →
task model on ``bikvil/task/<task>/model`` (received by a separate Zenoh client) → controller reproduces
the task in simulation by remote command. Everything on the bus is recorded to MCAP.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import typer


@dataclass
class JobResult:
    """Where the outputs of a main job are."""

    out: Path
    bundles: list[Path] = field(default_factory=list)
    model_json: Path | None = None
    pictures: list[Path] = field(default_factory=list)
    video: Path | None = None
    recordings: list[Path] = field(default_factory=list)
    success: bool | None = None
    timings: dict[str, float] = field(default_factory=dict)
    #: ``<service>_<stage>_s`` → seconds, summed over the demos (the services' stage latencies in their status)
    stages: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    graph_check: dict | None = None      # perceived graph against the ground-truth graph (truthcheck.compare)


def _say(msg: str) -> None:
    typer.echo(msg)


def make_bundles(task: str, demos: int, seed: int, out: Path, width: int, height: int) -> list[Path]:
    from bikvil_synth import world
    from bikvil_synth.bundle_writer import write_bundle

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with typer.progressbar(world.generate(task, demos, seed), length=demos, label="rendering demos") as bar:
        for sd in bar:
            paths.append(Path(write_bundle(sd, out, fmt="zip", width=width, height=height)))
    return paths


def upload(url: str, task: str, path: Path, token: str = "") -> dict:
    import httpx

    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with open(path, "rb") as f:
        r = httpx.post(f"{url}/v1/demos", data={"task": task}, files={"file": (path.name, f)},
                       headers=headers, timeout=120)
    if r.status_code >= 400:
        raise RuntimeError(f"upload of {path.name} refused ({r.status_code}): {r.text}")
    return r.json()


def wait_http(url: str, timeout: float) -> None:
    import httpx

    end = time.time() + timeout
    while time.time() < end:
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"ingest did not answer on {url} within {timeout:.0f} s")
