"""Tracking pixels through a video with dense optical flow.

Points are kept as FLOAT pixel coordinates (u, v) and the flow is sampled bilinearly at them:
``p_t = p_{t-1} + F_{t-1→t}(p_{t-1})``. Truncating to integer pixels every frame accumulates up to half a pixel
of error per frame (tens of pixels over a demo); keeping floats leaves only the flow's own error.

A point is checked every frame:
- forward-backward: ``‖p_t + F_{t→t-1}(p_t) − p_{t-1}‖ ≤ fb_max_px``;
- it stays inside the image and inside its object's mask (grown by ``mask_dilate_px``).
A point failing a check is flagged invalid and no longer follows its own flow (which sees the occluder). It is
frozen at its last position — or, with ``follow_when_lost``, carried along by its object's 2-D motion (a
similarity transform fitted by RANSAC to the object's valid points). With ``reacquire`` it becomes valid again
once its own flow passes both checks and agrees with the object's motion within ``reacquire_px``.
"""
from __future__ import annotations

import time
from typing import Callable, Protocol

import cv2
import numpy as np

from .settings import FlowSettings


class FlowBackend(Protocol):
    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Flow (H, W, 2) float32 from RGB image ``a`` to ``b``: pixel (u, v) of a moves to (u, v) + flow."""


class DISFlow:
    """OpenCV DIS optical flow, medium preset, on grey images.

    The medium preset stops at half resolution (finest scale 1), which underestimates motion of small objects in
    small images; ``finest_scale`` = -1 keeps the preset from 400 px width and uses full resolution below.
    """

    def __init__(self, finest_scale: int = -1):
        self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        self._finest = finest_scale
        self._width = 0

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ga = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY) if a.ndim == 3 else a
        gb = cv2.cvtColor(b, cv2.COLOR_RGB2GRAY) if b.ndim == 3 else b
        if ga.shape[1] != self._width:
            self._width = ga.shape[1]
            scale = self._finest if self._finest >= 0 else (1 if self._width >= 400 else 0)
            self._dis.setFinestScale(scale)
        return self._dis.calc(ga, gb, None)


def make_backend(s: FlowSettings) -> FlowBackend:
    """The configured flow backend (RAFT loads lazily and says clearly what is missing)."""
    if s.backend == "dis":
        return DISFlow(s.dis_finest_scale)
    if s.backend == "raft":
        from .raft import RAFTFlow
        return RAFTFlow(s.raft_weights, small=s.raft_small)
    raise ValueError(f"unknown flow backend {s.backend!r} (use dis or raft)")


def to_half(a: np.ndarray) -> np.ndarray:
    """``a.astype(float16)``, bit for bit, without numpy's slow path for results below float16's normal range
    (most of a flow field is near zero: 42 ms instead of 3 ms for a 640x480 pair). Those are
    round-half-even(|a| · 2²⁴) units of 2⁻²⁴, which are their float16 bit patterns (sign apart)."""
    a = np.asarray(a, np.float32)
    tiny = np.abs(a) < np.float32(2.0 ** -14)
    out = np.where(tiny, np.float32(0.0), a).astype(np.float16)
    t = a[tiny]
    out.view(np.uint16)[tiny] = (np.rint(np.abs(t) * np.float32(2.0 ** 24)).astype(np.uint16)
                                 | (np.signbit(t).astype(np.uint16) << 15))
    return out


class PairFlows:
    """Forward and backward flow between frames t-1 and t of ``rgb`` (T, H, W, 3), computed once on first use and
    kept (float16) so the mask propagation and the point tracking share them: ``flows(t) -> (fwd, bwd)``.
    With ``keep`` False only the last pair is kept (a single pass over the video). ``seconds``: time spent
    computing flows so far (wall clock, s), for the stage breakdown."""

    def __init__(self, rgb: np.ndarray, backend: FlowBackend, keep: bool = True):
        self.rgb, self.backend, self.keep = rgb, backend, keep
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.seconds = 0.0

    def __call__(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        fwd, bwd = self.half(t)
        return fwd.astype(np.float32), bwd.astype(np.float32)

    def half(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """The kept float16 (fwd, bwd) of pair t (a view is cheaper to convert once strided)."""
        if t not in self._cache:
            if not self.keep:
                self._cache.clear()
            a, b = self.rgb[t - 1], self.rgb[t]
            t0 = time.perf_counter()
            self._cache[t] = (to_half(self.backend(a, b)), to_half(self.backend(b, a)))
            self.seconds += time.perf_counter() - t0
        return self._cache[t]


def sample_bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Values of ``img`` (H, W, C) at float pixel positions ``pts`` (N, 2) = (u, v), bilinear, border replicated."""
    if len(pts) == 0:
        return np.zeros((0,) + img.shape[2:], dtype=np.float32)
    mx = np.ascontiguousarray(pts[:, 0], dtype=np.float32).reshape(-1, 1)
    my = np.ascontiguousarray(pts[:, 1], dtype=np.float32).reshape(-1, 1)
    out = cv2.remap(np.ascontiguousarray(img, dtype=np.float32), mx, my, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(len(pts), *img.shape[2:])


def inside(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N,) bool: the pixel nearest to each point lies in the image and in ``mask`` (H, W) bool."""
    H, W = mask.shape
    fin = np.isfinite(pts).all(axis=1)
    p = np.where(fin[:, None], pts, -1.0)
    u = np.round(p[:, 0]).astype(np.int64)
    v = np.round(p[:, 1]).astype(np.int64)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H) & fin
    res = np.zeros(len(pts), dtype=bool)
    res[ok] = mask[v[ok], u[ok]]
    return res


def _step(prev: np.ndarray, live: np.ndarray, fwd: np.ndarray, bwd: np.ndarray, region: np.ndarray | None,
          s: FlowSettings) -> tuple[np.ndarray, np.ndarray]:
    """One frame for one object's points: (P, 2) positions and (P,) valid at t from those at t-1."""
    cur, ok = prev.copy(), np.zeros(len(prev), bool)
    fin = np.isfinite(prev).all(axis=1)
    if not fin.any():
        return cur, ok
    area = region if region is not None else np.ones(fwd.shape[:2], bool)
    p = prev[fin].astype(np.float64)
    q = p + sample_bilinear(fwd, p)
    back = q + sample_bilinear(bwd, q)
    consistent = (np.linalg.norm(back - p, axis=1) <= s.fb_max_px) & inside(area, q)
    was = live[fin]
    good = consistent & was
    idx = np.flatnonzero(fin)
    cur[idx[good]], ok[idx[good]] = q[good], True
    rest = ~good
    if not rest.any() or not s.follow_when_lost or good.sum() < 3:
        return cur, ok
    A, _ = cv2.estimateAffinePartial2D(p[good].reshape(-1, 1, 2), q[good].reshape(-1, 1, 2), method=cv2.RANSAC,
                                       ransacReprojThreshold=1.0)
    if A is None:
        return cur, ok
    pred = p[rest] @ A[:, :2].T + A[:, 2]
    cur[idx[rest]] = pred
    if s.reacquire:
        back_ok = consistent[rest] & (np.linalg.norm(q[rest] - pred, axis=1) <= s.reacquire_px)
        r = idx[rest][back_ok]
        cur[r], ok[r] = q[rest][back_ok], True
    return cur, ok


def track_points(rgb: np.ndarray, start: dict[str, np.ndarray], masks: dict[str, np.ndarray] | None,
                 s: FlowSettings, backend: FlowBackend | None = None,
                 progress: Callable[[int, int], None] | None = None, flows: PairFlows | None = None,
                 ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Track each object's points from frame 0 through ``rgb`` (T, H, W, 3).

    ``start[obj]``: (P, 2) float pixel positions in frame 0 (NaN = not found); ``masks[obj]``: (T, H, W) bool or None
    (no stay-in-mask check); ``flows``: flows already computed for these frames (else from ``backend``).
    Returns ``(uv, valid)``: per object (T, P, 2) float32 and (T, P) bool.
    """
    flows = flows or PairFlows(rgb, backend or make_backend(s), keep=False)
    T = rgb.shape[0]
    grow = None
    if s.mask_dilate_px > 0:
        grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * s.mask_dilate_px + 1,) * 2)

    def region(obj: str, t: int) -> np.ndarray | None:
        if masks is None or obj not in masks:
            return None
        m = masks[obj][t].astype(np.uint8)
        return (cv2.dilate(m, grow) if grow is not None else m).astype(bool)

    uv = {o: np.full((T,) + p.shape, np.nan, np.float32) for o, p in start.items()}
    valid = {o: np.zeros((T, len(p)), bool) for o, p in start.items()}
    for o, p in start.items():
        uv[o][0] = p
        ok = np.isfinite(p).all(axis=1)
        m = region(o, 0)
        valid[o][0] = ok & (inside(m, p) if m is not None else ok)
    for t in range(1, T):
        fwd, bwd = flows(t)
        for o in start:
            uv[o][t], valid[o][t] = _step(uv[o][t - 1], valid[o][t - 1], fwd, bwd, region(o, t), s)
        if progress:
            progress(t, T - 1)
    return uv, valid
