"""Hands of one demo in 3-D: detect per frame, make handedness consistent, lift with depth, follow each hand
through detector misses by optical flow (``flow.py``) and fill short gaps (pure but for the MediaPipe model,
which ships inside the wheel and runs offline).

    result = estimate_demo(rgb_frames, depth_frames, camera, settings, masks=mask_frames, hands=["right_hand"])
    result.hands["right_hand"]    # (T, 21, 3) float32 metres, camera frame, NaN rows where not found
    result.tracked["right_hand"]  # (T,) bool: rows that came from optical flow, not from the detector
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bikvil_shared.camera import PinholeCamera as Intrinsics  # noqa: F401 - the one camera type

from .assign import HANDS, consistent_hands, same_hand
from .detect import Detection, HandDetector, HandposeError
from .flow import grey, track_misses
from .lift import PALM, lift_hand
from .settings import HandposeSettings


@dataclass
class HandResult:
    """Per hand: ``hands`` (T, 21, 3) float32 metres (NaN rows where not found; detector misses followed by
    optical flow, see ``flow_max_frames``, and short gaps interpolated, see ``fill_gap_frames``), ``score``
    (T,) detector confidence (``flow_score`` × the source detection's in tracked rows, 0 where not found and
    in filled rows), ``visible`` (T, 21) joints lifted from their own depth reading, ``tracked`` (T,) rows
    that came from optical flow; ``timings`` wall-clock seconds per stage: ``detect`` (MediaPipe, every frame),
    ``lift`` (to 3-D, both hands) and ``hand_flow`` (following the hands through detector misses)."""

    hands: dict[str, np.ndarray] = field(default_factory=dict)
    score: dict[str, np.ndarray] = field(default_factory=dict)
    visible: dict[str, np.ndarray] = field(default_factory=dict)
    tracked: dict[str, np.ndarray] = field(default_factory=dict)
    detections: int = 0
    timings: dict[str, float] = field(default_factory=dict)


def check_frame(rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray | None, cam: Intrinsics, where: str) -> None:
    """Shapes and types of one frame agree with the camera; HandposeError naming the frame otherwise."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise HandposeError(f"{where}: rgb must be (H, W, 3) uint8, got {getattr(rgb, 'dtype', '?')} "
                            f"{getattr(rgb, 'shape', '?')}")
    if rgb.shape[:2] != (cam.height, cam.width):
        raise HandposeError(f"{where}: rgb is {rgb.shape[1]}x{rgb.shape[0]} but the camera is {cam.width}x{cam.height}")
    if not isinstance(depth, np.ndarray) or depth.shape != rgb.shape[:2]:
        raise HandposeError(f"{where}: depth must be (H, W) = {rgb.shape[:2]}, got {getattr(depth, 'shape', '?')}")
    if mask is not None and mask.shape != rgb.shape[:2]:
        raise HandposeError(f"{where}: mask must be (H, W) = {rgb.shape[:2]}, got {mask.shape}")


def _select_expected(per_hand: dict[str, dict[int, Detection]], expected: Sequence[str] | None
                     ) -> dict[str, dict[int, Detection]]:
    """Keep the hands the demo is said to show; a single expected hand takes a lone track of the other label."""
    if not expected:
        return per_hand
    exp = [h for h in expected if h in HANDS]
    if len(exp) == 1:
        h = exp[0]
        other = HANDS[0] if h == HANDS[1] else HANDS[1]
        if not per_hand[h] and per_hand[other]:
            per_hand = {h: per_hand[other], other: {}}
    return {h: per_hand.get(h, {}) for h in exp}


def estimate_demo(rgb: Sequence[np.ndarray], depth: Sequence[np.ndarray], cam: Intrinsics,
                  settings: HandposeSettings | None = None, masks: Sequence[np.ndarray] | None = None,
                  hands: Sequence[str] | None = None, where: str = "demo",
                  detector: HandDetector | None = None, progress=None) -> HandResult:
    """Detect, label and lift the hands over a demo's frames (in order). ``depth`` in metres (NaN/0 missing).
    ``progress(done, total)`` is called after each detected frame when given."""
    s = settings or HandposeSettings()
    T = len(rgb)
    if T == 0:
        raise HandposeError(f"{where}: no frames")
    if len(depth) != T or (masks is not None and len(masks) not in (0, T)):
        raise HandposeError(f"{where}: {T} rgb frames but {len(depth)} depth frames"
                            + (f" and {len(masks)} masks" if masks is not None else ""))
    masks = masks if masks is not None and len(masks) else None
    own = detector is None
    det = detector or HandDetector(s)
    t_detect = time.perf_counter()
    try:
        per_frame = []
        for t in range(T):
            m = masks[t] if masks is not None else None
            check_frame(rgb[t], depth[t], m, cam, f"{where} frame {t}")
            per_frame.append(det.detect(rgb[t], f"{where} frame {t}"))
            if progress is not None:
                progress(t + 1, T)
    finally:
        if own:
            det.close()
    per_hand = consistent_hands(per_frame, cam.width, cam.height, s.track_gate, s.max_gap_frames,
                                s.side_prior, s.side_weight, s.duplicate_fraction, s.min_track_frames,
                                s.track_label_penalty)
    per_hand = _select_expected(per_hand, hands)
    out = HandResult(detections=sum(len(d) for d in per_frame))
    t_lift = time.perf_counter()
    out.timings = {"detect": t_lift - t_detect, "lift": 0.0, "hand_flow": 0.0}
    # flow at the detector's resolution (``detect_max_side_px``): its window and thresholds are in those pixels
    fs = min(1.0, s.detect_max_side_px / max(cam.width, cam.height)) if s.detect_max_side_px else 1.0
    grey_frames = [grey(f, fs) for f in rgb] if s.flow_max_frames > 0 and any(per_hand.values()) else []

    def lift(t: int, uv: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = masks[t] if masks is not None else None
        t0 = time.perf_counter()
        r = lift_hand(uv, world, np.asarray(depth[t], np.float64), cam.fx, cam.fy, cam.cx, cam.cy, s, m)
        out.timings["lift"] += time.perf_counter() - t0
        return r

    for name, seen in per_hand.items():
        if not seen:
            continue
        J = np.full((T, 21, 3), np.nan, np.float32)
        score = np.zeros(T, np.float32)
        vis = np.zeros((T, 21), bool)
        tracked = np.zeros(T, bool)
        for t, d in seen.items():
            X, v = lift(t, d.uv, d.world)
            if np.isfinite(X).all():
                J[t], score[t], vis[t] = X, d.score, v
        if grey_frames:
            found = {t: (d.uv + 0.5) * fs - 0.5 for t, d in seen.items() if np.isfinite(J[t]).all()}
            flow = track_misses(grey_frames, found, s, f"{where} {name}")
            for t, (uv, src, k) in sorted(flow.items(), key=lambda kv: kv[1][2]):   # nearest to a source first
                uv = (uv + 0.5) / fs - 0.5
                if s.flow_yields_to_other_hand and any(
                        t in per_hand[o] and same_hand(uv, per_hand[o][t].uv, s.duplicate_fraction)
                        for o in per_hand if o != name):
                    continue                             # the other hand is seen there: it is in front of this one
                prev = t - 1 if src < t else t + 1       # the row before along the track, lifted already
                if not np.isfinite(J[prev]).all():
                    continue                             # the track was given up there
                X, v = lift(t, uv, seen[src].world)
                step = float(np.linalg.norm(X[list(PALM)].mean(axis=0) - J[prev][list(PALM)].mean(axis=0)))
                if np.isfinite(X).all() and step <= s.flow_max_step_m:
                    J[t], score[t], vis[t], tracked[t] = X, s.flow_score * seen[src].score, v, True
        if np.isfinite(J).any():
            fill_gaps(J, s.fill_gap_frames)
            fill_gaps(J, s.fill_still_gap_frames, s.fill_still_max_m)
            out.hands[name], out.score[name], out.visible[name], out.tracked[name] = J, score, vis, tracked
    out.timings["hand_flow"] = time.perf_counter() - t_lift - out.timings["lift"]   # grey frames, flow, gaps
    return out


def fill_gaps(J: np.ndarray, max_gap: int, still_m: float | None = None) -> np.ndarray:
    """Fill, in place, runs of at most ``max_gap`` NaN rows of J (T, 21, 3) that lie between two found rows,
    by linear interpolation: J[t] = (1 − a) J[t0] + a J[t1], a = (t − t0) / (t1 − t0). With ``still_m`` only
    gaps across which the wrist (joint 0) moved at most that far are filled. Returns J."""
    if max_gap <= 0:
        return J
    found = np.flatnonzero(np.isfinite(J).all(axis=(1, 2)))
    for t0, t1 in zip(found[:-1], found[1:]):
        if still_m is not None and np.linalg.norm(J[t1, 0] - J[t0, 0]) > still_m:
            continue
        if 1 < t1 - t0 <= max_gap + 1:
            a = (np.arange(t0 + 1, t1) - t0)[:, None, None] / float(t1 - t0)
            J[t0 + 1:t1] = (1 - a) * J[t0] + a * J[t1]
    return J


def pass_through(keypoints: dict[str, np.ndarray], indices: Sequence[int], where: str = "bundle") -> HandResult:
    """Hand keypoints that came with a bundle ((N, 21, 3) metres per hand), taken at frame ``indices``."""
    out = HandResult()
    idx = np.asarray(indices, dtype=np.int64)
    for name, kp in keypoints.items():
        if name not in HANDS:
            raise HandposeError(f"{where}: unknown hand {name!r}; hands are {' and '.join(HANDS)}")
        a = np.asarray(kp, dtype=np.float32)
        if a.ndim != 3 or a.shape[1:] != (21, 3):
            raise HandposeError(f"{where}: {name} keypoints must be (N, 21, 3), got {a.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= a.shape[0]):
            raise HandposeError(f"{where}: {name} has {a.shape[0]} frames, frame {int(idx.max())} asked for")
        a = a[idx]
        ok = np.isfinite(a).all(axis=(1, 2))
        out.hands[name], out.score[name] = a, ok.astype(np.float32)
        out.visible[name] = np.repeat(ok[:, None], 21, axis=1)
    return out
