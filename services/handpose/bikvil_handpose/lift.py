"""Lifting 2-D hand landmarks to 3-D with depth and intrinsics, robust to occlusion (pure).

For joint j at pixel (u_j, v_j), with parent p(j) in the kinematic tree (wrist → finger bases → tips):

1. measured depth d_j = median of the valid depths in a (2r+1)² window around the pixel; missing when the
   window has none or an object mask covers the pixel (the paper's object-hand mask overlay: the object is in
   front of the joint);
2. plausibility: readings farther than ``hand_depth_band_m`` from the median depth of the palm joints are
   occluders or background; walking the tree from the wrist, a reading that differs from its nearest plausible
   ancestor a by more than the bone lengths between them (|d_j − d_a| > Σ L + ``chain_tolerance_m``, L from
   MediaPipe's metric world landmarks) is dropped too — first the wrist itself when it is that far from the
   median of the knuckles (5, 9, 13, 17), e.g. the forearm hides it. The rest are the *visible* joints;
3. re-basing (the paper's idea, with MediaPipe's relative depth w_j in place of a hand mesh): an occluded joint
   takes its nearest visible ancestor b (else the first visible joint in ``ANCHOR_PRIORITY``) and
   z_j = d_b + σ(w_j − w_b). σ = ±1: one image cannot tell a hand from its depth mirror image and MediaPipe's
   relative depth does come out mirrored, so the sign that best fits the visible readings is used
   (``fit_depth_sign``). Every z is pushed back by ``joint_depth_offset_m`` (skin surface → joint centre);
4. back-projection: X_j = ((u_j − cx) z_j / fx, (v_j − cy) z_j / fy, z_j).
"""
from __future__ import annotations

import numpy as np

from bikvil_shared.camera import backproject
from bikvil_shared.hand import KNUCKLES, PALM, PARENT  # noqa: F401 - the one 21-joint skeleton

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




def plausible(d: np.ndarray, world: np.ndarray, band: float, chain_tol: float) -> np.ndarray:
    """(21,) bool: depth readings that fit a hand (step 2 of the module docstring)."""
    ok = np.isfinite(d)
    if not ok.any():
        return ok
    palm = [j for j in PALM if ok[j]]
    ref = float(np.median(d[palm] if palm else d[ok]))
    ok &= np.abs(np.where(ok, d, ref) - ref) <= band
    bone = np.array([0.0] + [float(np.linalg.norm(world[j] - world[PARENT[j]])) for j in range(1, 21)])
    mcp = [j for j in KNUCKLES if ok[j]]
    if ok[0] and len(mcp) >= 2:  # the root itself may be the outlier (a forearm in front of the wrist)
        reach = float(np.median(bone[mcp]))
        if abs(d[0] - float(np.median(d[mcp]))) > reach + chain_tol:
            ok[0] = False
    for j in range(1, 21):  # parents come before children in this order
        if not ok[j]:
            continue
        a, length = PARENT[j], bone[j]
        while a >= 0 and not ok[a]:
            length += bone[a]
            a = PARENT[a]
        if a >= 0 and abs(d[j] - d[a]) > length + chain_tol:
            ok[j] = False
    return ok


def _depth_sign(d: np.ndarray, wz: np.ndarray, visible: np.ndarray, anchor: int) -> float:
    """+1 or −1: which of MediaPipe's relative depth or its mirror fits the visible readings better."""
    rel_d, rel_w = d[visible] - d[anchor], wz[visible] - wz[anchor]
    if rel_d.size < 3:
        return 1.0
    return 1.0 if np.median(np.abs(rel_d - rel_w)) <= np.median(np.abs(rel_d + rel_w)) else -1.0


def lift_hand(uv: np.ndarray, world: np.ndarray, depth: np.ndarray, fx: float, fy: float, cx: float, cy: float,
              settings: HandposeSettings, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(21, 3) joints in metres (camera frame) and (21,) bool visible; all-NaN joints when no joint is usable.

    ``uv`` (21, 2) pixels, ``world`` (21, 3) MediaPipe world landmarks (metres, relative), ``depth`` (H, W)
    metres with NaN/0 missing, ``mask`` (H, W) object ids (0 = no object) or None.
    """
    s = settings
    d = window_depth(depth, uv, s.depth_window_px, s.min_depth_m, s.max_depth_m, mask)
    visible = plausible(d, world, s.hand_depth_band_m, s.chain_tolerance_m)
    if visible.sum() < max(s.min_visible_joints, 1):
        return np.full((len(uv), 3), np.nan), visible
    anchor = next(j for j in ANCHOR_PRIORITY if visible[j])
    wz = world[:, 2] * (_depth_sign(d, world[:, 2], visible, anchor) if s.fit_depth_sign else 1.0)
    z = d.copy()
    for j in range(21):
        if visible[j]:
            continue
        b = PARENT[j]
        while b >= 0 and not visible[b]:
            b = PARENT[b]
        b = anchor if b < 0 else b
        z[j] = d[b] + (wz[j] - wz[b])
    z = z + s.joint_depth_offset_m
    return backproject(uv, z, fx, fy, cx, cy), visible
