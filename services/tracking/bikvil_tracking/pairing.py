"""Pairing a demo's complete frames with its hand keypoints (handpose's HandTracks) before tracking (no I/O).

A demo is tracked when its frames are complete and either its hands are in or ``wait_s`` (seconds, the
``hands_wait_s`` setting) have passed since the frames completed; hands may arrive before the frames (ingest
passes a bundle's keypoints on before its frames) or after (handpose needs all frames first). Times are
``time.monotonic()`` seconds passed in by the caller.

    p = HandsPairing(wait_s=120, count=lambda buf: buf.head.total)
    p.frames(("t", "d0"), buf, now)   # → (buf, hands) when the hands are already in, else None
    p.hands(("t", "d0"), hands, now)  # → (buf, hands) when the frames are already complete, else None
    p.due(now)                        # → [(buf, None), ...]: demos whose wait ran out
    p.rejected                        # → why hands of the wrong length were dropped
"""
from __future__ import annotations

from typing import Any, Callable, Hashable

import numpy as np

from bikvil_proto.perception import HandTracks
from bikvil_shared.hand_tracks import keypoints_of


class HandsError(ValueError):
    """A HandTracks message that tracking cannot use; the message names the demo and hand."""


def hands_of(msg: HandTracks) -> dict[str, np.ndarray]:
    """The keypoints of a HandTracks as track_demo takes them: name → (T, 21, 3) float64, camera frame (OpenCV
    axes), metres, NaN rows where not found; HandTracks already are in that frame and unit (handpose lifts
    its detections with the demo's own intrinsics and depth, as bench_perception passes them). Raises
    HandsError when a hand's shape is not (T, 21, 3) with T its time stamps, or it holds ±inf."""
    try:
        return keypoints_of(msg)
    except ValueError as e:
        raise HandsError(str(e)) from None


def fit_frames(hands: dict[str, np.ndarray], n_frames: int, where: str) -> dict[str, np.ndarray]:
    """``hands`` (from :func:`hands_of`) when every hand has ``n_frames`` rows (the demo's frames), else
    HandsError naming ``where``, the hand and both counts."""
    for name, a in hands.items():
        if a.shape[0] != n_frames:
            raise HandsError(f"{where}: hands/{name}: {a.shape[0]} frames, but the demo has {n_frames}")
    return hands


class HandsPairing:
    """Demos waiting for their hands (after complete frames) or for their frames (after hands); not thread-safe
    (the service calls it under its lock). ``count(frames)``: a demo's frame count; hands of another length
    are dropped (the frames keep waiting) and their reason appended to ``rejected``. ``max_pending``: hands
    kept for demos whose frames never came."""

    def __init__(self, wait_s: float, count: Callable[[Any], int], max_pending: int = 1000):
        self.wait_s = float(wait_s)
        self.count = count
        self.max_pending = int(max_pending)
        self.rejected: list[str] = []                                   # why hands were dropped (drained by the caller)
        self._frames: dict[Hashable, tuple[Any, float]] = {}            # key → (frames, deadline)
        self._hands: dict[Hashable, dict[str, np.ndarray]] = {}

    def _fits(self, key: Hashable, frames: Any, hands: dict[str, np.ndarray]) -> bool:
        try:
            fit_frames(hands, self.count(frames), f"HandTracks of {'/'.join(map(str, key))}")
            return True
        except HandsError as e:
            self.rejected.append(str(e))
            return False

    def frames(self, key: Hashable, frames: Any, now: float) -> tuple[Any, dict | None] | None:
        """A demo's frames are complete: the job when its hands are in (or no wait is set), else None (it waits
        until ``now + wait_s``). Frames of a demo already waiting replace them and keep its deadline."""
        kept = self._hands.pop(key, None)
        if kept is not None and self._fits(key, frames, kept):
            self._frames.pop(key, None)
            return frames, kept
        if self.wait_s <= 0:
            return frames, None
        old = self._frames.get(key)
        self._frames[key] = (frames, old[1] if old else now + self.wait_s)
        return None

    def hands(self, key: Hashable, hands: dict[str, np.ndarray], now: float) -> tuple[Any, dict] | None:
        """A demo's hands: the job when its frames wait for them, else None (kept for its frames; newer hands
        replace older ones)."""
        if key in self._frames:
            if not self._fits(key, self._frames[key][0], hands):
                return None
            return self._frames.pop(key)[0], hands
        self._hands.pop(key, None)
        self._hands[key] = hands
        while len(self._hands) > self.max_pending:
            self._hands.pop(next(iter(self._hands)))
        return None

    def due(self, now: float) -> list[tuple[Any, None]]:
        """The demos whose frames waited ``wait_s`` without hands, to be tracked without them."""
        late = [k for k, (_, dl) in self._frames.items() if dl <= now]
        return [(self._frames.pop(k)[0], None) for k in late]

    def forget(self, key: Hashable) -> None:
        """Drop what is kept for a demo (it was tracked: hands arriving later are not kept for it)."""
        self._hands.pop(key, None)
        self._frames.pop(key, None)

    @property
    def waiting(self) -> list[Hashable]:
        """Keys of the demos whose frames wait for hands."""
        return list(self._frames)
