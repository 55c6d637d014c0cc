"""Checks of the bus messages ingest acts on (pure: message, key and stored state in, a refusal reason out).

Bus messages are input like HTTP requests. On a TLS bus the router's access rules already decide who may put
where (only the learner puts ``bikvil/task/*/model``; only ingest, tracking, handpose and the learner put demo
status); these checks hold on the open embedded bus too and catch a service sending what is not its to send:

- **model update** (:func:`model_problem`): the task is a valid name equal to the key's; ``header.source`` is
  a learner instance (``learner`` or ``learner-…``); the revision follows the stored one: greater, by at most
  ``max_step`` (updates missed while ingest was down), or equal with the same model (the learner re-announcing
  after a restart). A forged revision 2^40 is refused, so it cannot shadow every real one after it.
- **failure** (:func:`failure_problem`): a ``DemoStatus(stage="failed")`` counts only from the service that owns
  the demo's current stage — tracking or handpose while their result is missing, the learner once the trajectory
  is out — and its ``service`` field must agree with ``header.source``.

Every refusal is logged by the caller with the reason (what, from whom, why).
"""
from __future__ import annotations

from bikvil_shared import topics

#: who may fail a demo at each stage (bundle demos; a trajectory upload goes straight to the learner)
STAGE_OWNERS = {"accepted": ("tracking", "handpose"), "tracking": ("tracking", "handpose"),
                "handpose": ("tracking", "handpose"), "trajectory": ("learner",)}


def service_of(source: str) -> str:
    """The service an instance name belongs to: ``learner-host1`` → ``learner`` (instances are
    ``<service>-<host or pid>``, see deploy/entrypoint.sh and Bus)."""
    return (source or "").split("-", 1)[0]


def model_problem(key: str, msg, stored, max_step: int) -> str | None:
    """Why a TaskModelUpdate heard on ``key`` must not be kept (None: keep it). ``stored``: the one kept."""
    try:
        key_task = topics.TASK_MODEL.parse(key)["task"]
    except ValueError as e:
        return f"bad key: {e}"
    task = msg.model.task
    try:
        topics.check_name("task", task)
    except ValueError as e:
        return f"bad task in the model: {e}"
    if task != key_task:
        return f"the model is of task {task!r} but was published on the key of task {key_task!r}"
    if service_of(msg.header.source) != "learner":
        return f"sent by {msg.header.source or 'an unnamed source'!r}, not by the learner"
    if msg.revision < 1:
        return f"revision {msg.revision} is not positive"
    if stored is None:
        if msg.revision > max_step:
            return f"first revision {msg.revision} is beyond the largest accepted step {max_step}"
        return None
    if msg.revision == stored.revision:
        return None if msg.model == stored.model else \
            f"revision {msg.revision} again with a different model (the stored one is kept)"
    if msg.revision < stored.revision:
        return f"revision {msg.revision} is older than the stored {stored.revision}"
    if msg.revision - stored.revision > max_step:
        return (f"revision {msg.revision} jumps more than {max_step} past the stored {stored.revision} "
                "(a forged revision would shadow every real one)")
    return None


def is_repeat(msg, stored) -> bool:
    """The learner re-announcing the revision already kept (nothing to store)."""
    return stored is not None and msg.revision == stored.revision and msg.model == stored.model


def failure_problem(msg, rec) -> str | None:
    """Why a DemoStatus(stage="failed") must not fail demo ``rec`` (None: it may)."""
    claimed = msg.service or service_of(msg.header.source)
    sender = service_of(msg.header.source)
    if msg.service and sender != msg.service:
        return f"says it is from {msg.service!r} but was sent by {msg.header.source or 'an unnamed source'!r}"
    owners = STAGE_OWNERS.get(rec.stage, ()) if rec.kind == "bundle" else \
        (("learner",) if rec.stage in ("accepted", "trajectory") else ())
    owners = tuple(o for o in owners if o not in rec.stages_done)
    if claimed not in owners:
        return (f"{claimed or 'an unnamed service'!r} does not own the demo's stage {rec.stage!r} "
                f"(only {', '.join(owners) or 'nobody'} may fail it now)")
    return None
