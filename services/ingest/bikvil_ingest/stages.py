"""The demo state machine's timing and failure rules (pure: no bus, no disk).

Each demo's record keeps, per hand-over stage (``perception``: frames sent to tracking and handpose; ``learner``:
the trajectory handed to the learner), the number of attempts made and the wall-clock time ``due`` (Unix seconds)
at which the stage must have moved on. Ingest's ticker resumes every demo whose ``due`` has passed, so a lost
message, a dead service or a restart of ingest itself (the record is persisted) never leaves a demo stuck.

Attempt ``n`` (1-based) that failed transiently waits

    backoff(n) = min(cap_s, base_s · factor^(n-1))      [s]

before attempt ``n + 1``; after ``max_attempts`` the demo fails with the last reason. A permanent failure (the
receiver refused the message as invalid) fails the demo at once, with the receiver's reason.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from bikvil_proto import Ack, ErrorReply

#: hand-over stages with attempts and deadlines
PERCEPTION, LEARNER = "perception", "learner"
#: demo stages whose hand-over is to perception / to the learner
STAGE_OF = {"accepted": PERCEPTION, "tracking": PERCEPTION, "handpose": PERCEPTION, "trajectory": LEARNER}
#: ErrorReply codes that mean "this message will never be accepted": not retried
PERMANENT_CODES = frozenset({"bad_request", "refused", "invalid", "not_usable"})


@dataclass(frozen=True)
class RetryPolicy:
    """Backoff of a hand-over stage (seconds) and the most attempts before the demo fails."""

    base_s: float = 0.5
    factor: float = 2.0
    cap_s: float = 30.0
    max_attempts: int = 10

    def backoff(self, attempt: int) -> float:
        """Seconds to wait after failed attempt ``attempt`` (1-based)."""
        return min(self.cap_s, self.base_s * self.factor ** max(0, attempt - 1))


@dataclass(frozen=True)
class Outcome:
    """What one hand-over attempt came to: ``kind`` ok | transient | permanent, the reason, the reply's detail."""

    kind: str
    reason: str = ""
    detail: dict | None = None


def classify(reply: Any = None, error: BaseException | None = None) -> Outcome:
    """An acknowledgement is ``ok``; an ErrorReply with a code of :data:`PERMANENT_CODES` is ``permanent``; no
    reply (timeout), a broken link or any other refusal (``internal``, a full disk) is ``transient``."""
    if error is not None:
        kind = "timeout" if isinstance(error, TimeoutError) else type(error).__name__
        return Outcome("transient", f"{kind}: {error}")
    if isinstance(reply, Ack) and reply.ok:
        return Outcome("ok", reply.message, dict(reply.detail))
    if isinstance(reply, ErrorReply):
        return Outcome("permanent" if reply.code in PERMANENT_CODES else "transient", f"{reply.code}: {reply.message}")
    return Outcome("transient", f"unexpected reply {type(reply).__name__}")


def after_failure(stage: str, attempt: int, outcome: Outcome, policy: RetryPolicy) -> tuple[float | None, str]:
    """(seconds until the next attempt, or None when the demo fails now; the message for the demo's record)."""
    if outcome.kind == "permanent":
        return None, f"{stage} refused the demo (permanent, not retried): {outcome.reason}"
    if attempt >= policy.max_attempts:
        return None, f"{stage} hand-over gave up after {attempt} attempts (transient failures); last: {outcome.reason}"
    wait = policy.backoff(attempt)
    return wait, (f"{stage} hand-over attempt {attempt} failed (transient: {outcome.reason}); "
                  f"retry {attempt + 1} of {policy.max_attempts} in {wait:.1f} s")


def due_demos(records, now: float) -> list[str]:
    """Ids of the demos in a hand-over stage whose deadline ``due`` (Unix s) has passed."""
    return [r.id for r in records if r.stage in STAGE_OF and r.due and r.due <= now]
