"""Work sharing among tracking replicas: each demo belongs to exactly one live replica.

Every replica receives every FrameBatch (Zenoh pub/sub fans out) and assembles every demo. When a demo is
complete, each replica asks the bus which tracking replicas are alive (their liveliness tokens
``bikvil/alive/tracking/<instance>``) and computes the demo's owner by rendezvous hashing (highest random weight):

    owner(key) = argmax over live instances i of sha256(key + "|" + i)

All replicas compute the same owner from the same membership without talking to each other; only the owner
tracks and publishes, the others drop the frames. Adding or removing a replica moves only the demos that hash to
it (1/N of them). ``key`` is ``task/demo`` (default) or ``task`` (``share_by="task"``: all demos of a task on one
replica, needed when replicas do not share the data directory that holds each task's canonical points).

Limits: if membership changes while a demo completes (a replica joins or dies within the liveliness delay), two
replicas may both process it (the result is the same; the learner takes the latest) or, when the owner dies
after deciding, nobody does — ingest can re-publish the demo.
"""
from __future__ import annotations

import hashlib


def share_key(task: str, demo: str, by: str = "demo") -> str:
    return task if by == "task" else f"{task}/{demo}"


def owner(key: str, instances: list[str] | set[str]) -> str:
    """The instance that owns ``key`` among ``instances`` (rendezvous hashing); ValueError when empty."""
    live = sorted(set(instances))
    if not live:
        raise ValueError("no live tracking instance to own the demo")
    return max(live, key=lambda i: hashlib.sha256(f"{key}|{i}".encode()).digest())
