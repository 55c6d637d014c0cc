"""The synthetic task world: ``generate(task, n_demos, seed)`` scripts demos of one task style.

Deterministic for a seed: demo i of a task draws everything (object instances, poses, timing, camera,
hand size) from ``numpy.random.default_rng([seed, crc32(task), i])``.
"""
from __future__ import annotations

import zlib

import numpy as np

from .scene import SynthDemo
from .tasks import SCRIPTS
from .tasks.base import Script

#: every task style the world can script, e.g. "place_spoon_1", "pour_water"
TASKS: tuple[str, ...] = tuple(SCRIPTS)


def demo_name(i: int) -> str:
    """The name of demo i (also its file stem)."""
    return f"demo_{i:03d}"


def generate_one(task: str, i: int, seed: int = 0) -> SynthDemo:
    """Demo i of ``task`` for ``seed``."""
    if task not in SCRIPTS:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    rng = np.random.default_rng([int(seed), zlib.crc32(task.encode()), int(i)])
    style = task.rsplit("_", 1)[1] if task.startswith("place_spoon_") else "default"
    s = Script(task=task, style=style, demo=demo_name(i), rng=rng, duration=30.0, index=int(i))
    s = SCRIPTS[task](s)
    return s.build()


def generate(task: str, n_demos: int, seed: int = 0) -> list[SynthDemo]:
    """``n_demos`` demos of ``task`` (deterministic for ``seed``)."""
    if n_demos < 1:
        raise ValueError(f"n_demos must be at least 1, got {n_demos}")
    return [generate_one(task, i, seed) for i in range(n_demos)]
