"""Following a hand's 2-D keypoints through detector misses by optical flow (pure, OpenCV).

A held hand is often missed by the detector for a few frames (turned edge-on, partly hidden by the object or
the other hand) while it is plainly in view. Starting from the last frame where the hand was found, its 21
keypoints are tracked into the next frame by pyramidal Lucas-Kanade flow on the grey images and back again
(forward-backward check: a point whose round trip ends more than ``flow_fb_max_px`` from where it started is
dropped). From the points that pass (at least ``flow_min_points``), a 2-D similarity (rotation, scale,
translation; RANSAC) moving the previous keypoints to the tracked ones is estimated and applied to all 21, so
the hand keeps the shape the detector last saw. This is repeated frame by frame, forward in time from each
detection and backward from the next one, for at most ``flow_max_frames`` frames; a frame reached both ways
takes the nearer source. The tracked keypoints are lifted to 3-D from depth like a detection (by the caller,
:func:`.core.estimate_demo`, which with ``flow_yields_to_other_hand`` also drops a tracked frame, and the rest of
that track, where the other hand is detected on the same pixels (:func:`.assign.same_hand`): that hand passed in front of this one and the flow
follows it — place_spoon_1 s3 demo_004, 320x240: the right hand's keypoints carried onto the left one for 18
frames, 11 cm off, and the spoon handed to the wrong hand).

    tracked = track_misses(grey_frames, {t: uv (21, 2) of frames where the hand was found}, settings)
    tracked[t] = (uv (21, 2), source frame, steps from it)
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .detect import HandposeError
from .settings import HandposeSettings


def grey(rgb: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """uint8 luminance of an (H, W, 3) uint8 RGB frame, shrunk by ``scale`` ≤ 1 (area averaging)."""
    import cv2

    g = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    if scale < 1.0:
        h, w = g.shape
        g = cv2.resize(g, (max(int(round(w * scale)), 1), max(int(round(h * scale)), 1)),
                       interpolation=cv2.INTER_AREA)
    return g


def flow_step(prev: np.ndarray, nxt: np.ndarray, uv: np.ndarray, s: HandposeSettings) -> np.ndarray | None:
    """Keypoints ``uv`` (N, 2) of grey image ``prev`` moved into ``nxt`` (see the module docstring), or None
    when too few points survive the forward-backward check or the hand leaves the image."""
    import cv2

    p0 = np.ascontiguousarray(uv, dtype=np.float32).reshape(-1, 1, 2)
    win = (int(s.flow_window_px), int(s.flow_window_px))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, nxt, p0, None, winSize=win, maxLevel=s.flow_levels, criteria=crit)
    if p1 is None:
        return None
    p2, st2, _ = cv2.calcOpticalFlowPyrLK(nxt, prev, p1, None, winSize=win, maxLevel=s.flow_levels, criteria=crit)
    if p2 is None:
        return None
    fb = np.linalg.norm((p2 - p0).reshape(-1, 2), axis=1)
    good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= s.flow_fb_max_px)
    if int(good.sum()) < max(s.flow_min_points, 2):
        return None
    a, b = p0.reshape(-1, 2)[good], p1.reshape(-1, 2)[good]
    M, inl = cv2.estimateAffinePartial2D(a, b, method=cv2.RANSAC, ransacReprojThreshold=s.flow_fb_max_px)
    if M is None or int(inl.sum()) < max(s.flow_min_points, 2):
        return None
    scale = float(np.hypot(M[0, 0], M[1, 0]))
    if not (1.0 / s.flow_max_scale_step <= scale <= s.flow_max_scale_step):
        return None
    out = np.asarray(uv, np.float64) @ M[:, :2].T + M[:, 2]
    h, w = nxt.shape[:2]
    inside = (out[:, 0] >= 0) & (out[:, 0] <= w - 1) & (out[:, 1] >= 0) & (out[:, 1] <= h - 1)
    if inside.mean() < 0.5:   # the hand has left the image
        return None
    return out


def _sweep(grey_frames: Sequence[np.ndarray], found: dict[int, np.ndarray], order: range,
           s: HandposeSettings) -> dict[int, tuple[np.ndarray, int, int]]:
    """One direction: frames of ``order`` not in ``found`` reached by flow from the last found one."""
    out: dict[int, tuple[np.ndarray, int, int]] = {}
    cur, src, k, prev_t = None, -1, 0, None
    for t in order:
        if t in found:
            cur, src, k = found[t], t, 0
        elif cur is not None and k < s.flow_max_frames:
            nxt = flow_step(grey_frames[prev_t], grey_frames[t], cur, s)
            if nxt is None:
                cur = None
            else:
                cur, k = nxt, k + 1
                out[t] = (cur, src, k)
        else:
            cur = None
        prev_t = t
    return out


def track_misses(grey_frames: Sequence[np.ndarray], found: dict[int, np.ndarray], settings: HandposeSettings,
                 where: str = "demo") -> dict[int, tuple[np.ndarray, int, int]]:
    """Frame → (uv (21, 2) pixels, source frame, steps) for frames without a found hand that flow reaches
    from a found one (forward or backward, the nearer source wins). ``found``: frame → (21, 2) keypoints."""
    s = settings
    if s.flow_max_frames <= 0 or not found:
        return {}
    T = len(grey_frames)
    for t, uv in found.items():
        if not 0 <= t < T:
            raise HandposeError(f"{where}: keypoints given for frame {t} of {T}")
        if np.shape(uv) != (21, 2) or not np.isfinite(uv).all():
            raise HandposeError(f"{where} frame {t}: keypoints must be finite (21, 2) pixels, got {np.shape(uv)}")
    for t, g in enumerate(grey_frames):
        if not isinstance(g, np.ndarray) or g.ndim != 2 or g.dtype != np.uint8 or g.shape != grey_frames[0].shape:
            raise HandposeError(f"{where} frame {t}: grey frames must be (H, W) uint8 of one size, got "
                                f"{getattr(g, 'dtype', '?')} {getattr(g, 'shape', '?')}")
    fwd = _sweep(grey_frames, found, range(T), s)
    bwd = _sweep(grey_frames, found, range(T - 1, -1, -1), s)
    out = dict(fwd)
    for t, v in bwd.items():
        if t not in out or v[2] < out[t][2]:
            out[t] = v
    return out
