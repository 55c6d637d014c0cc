"""Lifting 2-D hand landmarks to 3-D with depth and intrinsics, robust to occlusion (pure).

For joint j at pixel (u_j, v_j):

1. measured depth d_j = median of the valid depths in a (2r+1)² window around the pixel (missing when the
   window has none, or when an object mask covers the pixel: the object is in front of the joint);
2. MediaPipe's world landmarks give each joint's depth relative to the hand, w_j (metres), so
   c_j = d_j − σ·w_j estimates one number for the whole hand; c = median_j c_j. σ = ±1: a single image
   cannot tell a hand from its depth mirror image, and MediaPipe's relative depth does come out mirrored
   (fingers towards instead of away from the camera), so the sign with more joints agreeing with the depth
   readings is taken (``fit_depth_sign``);
3. a joint is *visible* when |c_j − c| ≤ ``occlusion_tolerance_m``; otherwise its depth reading belongs to
   something in front of (or behind) it;
4. re-basing (the paper's idea, with MediaPipe's relative depth in place of a hand mesh): the anchor a is the
   first visible joint in ``ANCHOR_PRIORITY``; visible joints keep z_j = d_j, the others get
   z_j = d_a + σ(w_j − w_a); every z is pushed back by ``joint_depth_offset_m`` (skin surface → joint centre);
5. back-projection: X_j = ((u_j − cx) z_j / fx, (v_j − cy) z_j / fy, z_j).
"""
from __future__ import annotations

import numpy as np

from .settings import ANCHOR_PRIORITY, HandposeSettings


def window_depth(depth: np.ndarray, uv: np.ndarray, radius: int, min_d: float, max_d: float,
                 mask: np.ndarray | None = None) -> np.ndarray:
    """(N,) median valid depth around each pixel ``uv`` (N, 2); NaN where none (or the mask marks an object)."""
    h, w = depth.shape
    out = np.full(len(uv), np.nan)
    for j, (u, v) in enumerate(uv):
        if not (np.isfinite(u) and np.isfinite(v)):
            continue
        c, r = int(round(u)), int(round(v))
        if not (0 <= c < w and 0 <= r < h):
            continue
        if mask is not None and mask[r, c] != 0:
            continue
        win = depth[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1]
        vals = win[np.isfinite(win) & (win >= min_d) & (win <= max_d)]
        if vals.size:
            out[j] = float(np.median(vals))
    return out


def backproject(uv: np.ndarray, z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(N, 3) camera-frame points of pixels ``uv`` at depths ``z``."""
    return np.stack([(uv[:, 0] - cx) * z / fx, (uv[:, 1] - cy) * z / fy, z], axis=1)


def lift_hand(uv: np.ndarray, world: np.ndarray, depth: np.ndarray, fx: float, fy: float, cx: float, cy: float,
              settings: HandposeSettings, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(21, 3) joints in metres (camera frame) and (21,) bool visible; all-NaN joints when no joint is usable.

    ``uv`` (21, 2) pixels, ``world`` (21, 3) MediaPipe world landmarks (metres, relative), ``depth`` (H, W)
    metres with NaN/0 missing, ``mask`` (H, W) object ids (0 = no object) or None.
    """
    s = settings
    d = window_depth(depth, uv, s.depth_window_px, s.min_depth_m, s.max_depth_m, mask)
    ok = np.isfinite(d)
    visible = np.zeros(len(uv), bool)
    if ok.sum() < max(s.min_visible_joints, 1):
        return np.full((len(uv), 3), np.nan), visible
    best = None
    for sign in ((1.0, -1.0) if s.fit_depth_sign else (1.0,)):
        wz = sign * world[:, 2]
        cj = d - wz
        c = float(np.median(cj[ok]))
        resid = np.abs(cj - c)
        vis = ok & (resid <= s.occlusion_tolerance_m)
        key = (int(vis.sum()), -float(np.median(resid[ok])))
        if best is None or key > best[0]:
            best = (key, wz, vis)
    _key, wz, visible = best
    if visible.sum() < max(s.min_visible_joints, 1):
        return np.full((len(uv), 3), np.nan), visible
    anchor = next(j for j in ANCHOR_PRIORITY if j < len(uv) and visible[j])
    z = np.where(visible, d, d[anchor] + (wz - wz[anchor])) + s.joint_depth_offset_m
    return backproject(uv, z, fx, fy, cx, cy), visible
