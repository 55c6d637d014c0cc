"""From tracked pixels to 3-D trajectories: depth lookup, outlier removal, gap filling, smoothing.

Pinhole back-projection with depth z at pixel (u, v): ``X = ((u − cx) z / fx, (v − cy) z / fy, z)``.
z is the median of the valid depths (> ``min_depth_m``, inside the object's mask when one is given) in a
(2k+1)² window around the point, which rejects single missing or flying pixels.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter
from scipy.spatial import cKDTree
from sklearn.neighbors import LocalOutlierFactor

from bikvil_shared.geometry import kabsch

from .settings import LiftSettings


def backproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points of pixels ``uv`` (N, 2) at depths ``z`` (N,)."""
    x = (uv[:, 0] - K[0, 2]) * z / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def window_depth(depth: np.ndarray, uv: np.ndarray, k: int, min_depth: float,
                 mask: np.ndarray | None = None) -> np.ndarray:
    """(N,) median depth around each point (NaN where no valid depth in the window)."""
    H, W = depth.shape
    d = depth.astype(np.float32).copy()
    d[~(d > min_depth)] = np.nan
    if mask is not None:
        d[~mask] = np.nan
    pad = np.pad(d, k, constant_values=np.nan)
    u = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, W - 1)
    v = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, H - 1)
    offs = np.arange(-k, k + 1)
    rows = (v[:, None, None] + k + offs[None, :, None])
    cols = (u[:, None, None] + k + offs[None, None, :])
    win = pad[rows, cols].reshape(len(uv), -1)
    out = np.full(len(uv), np.nan, np.float32)
    has = np.isfinite(win).any(axis=1)
    if has.any():
        out[has] = np.nanmedian(win[has], axis=1)
    return out


def masked_cloud(depth: np.ndarray, mask: np.ndarray, K: np.ndarray, s: LiftSettings,
                 max_points: int = 2000) -> np.ndarray | None:
    """(N, 3) points of the object's masked depth (None when fewer than ``icp_min_points``)."""
    v, u = np.nonzero(mask & (depth > s.min_depth_m))
    if len(v) < s.icp_min_points:
        return None
    if len(v) > max_points:
        k = np.linspace(0, len(v) - 1, max_points).astype(int)
        v, u = v[k], u[k]
    return backproject(np.stack([u, v], 1).astype(np.float64), depth[v, u].astype(np.float64), K)


def lof_inliers(pts: np.ndarray, s: LiftSettings) -> np.ndarray:
    """(N,) bool: not a local outlier (LOF score ≤ ``lof_threshold``) among the object's points in one frame."""
    n = len(pts)
    if n <= s.lof_neighbors + 1:
        return np.ones(n, bool)
    lof = LocalOutlierFactor(n_neighbors=s.lof_neighbors)
    lof.fit(pts)
    return -lof.negative_outlier_factor_ <= s.lof_threshold


def icp(src: np.ndarray, dst: np.ndarray, s: LiftSettings) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) moving points ``src`` onto the cloud ``dst``: trimmed point-to-point ICP, started by matching
    the centroids (objects may have moved far while unseen)."""
    tree = cKDTree(dst)
    R, t = np.eye(3), dst.mean(axis=0) - src.mean(axis=0)
    keep = max(3, int(s.icp_trim * len(src)))
    for _ in range(s.icp_iterations):
        cur = src @ R.T + t
        d, j = tree.query(cur)
        sel = np.argsort(d)[:keep]
        R, t = kabsch(src[sel], dst[j[sel]])
    return R, t


def fill_rigid(xyz: np.ndarray, valid: np.ndarray, s: LiftSettings,
               clouds: list[np.ndarray | None] | None = None) -> np.ndarray:
    """Fill invalid points by the object's rigid motion: for frame t, (R, t) = Kabsch from the reference
    positions of the points valid at t (their first valid position) to their positions at t; invalid points =
    R · reference + t. With too few valid points, (R, t) comes from ICP of the previous frame's points to the
    object's masked depth cloud ``clouds[t]``; without one, the previous frame's positions are kept."""
    T, P, _ = xyz.shape
    out = xyz.copy()
    ref = np.full((P, 3), np.nan)
    for t in range(T):  # reference = first valid position of each point
        new = valid[t] & ~np.isfinite(ref).all(axis=1)
        ref[new] = xyz[t, new]
    have_ref = np.isfinite(ref).all(axis=1)
    need = max(3, int(s.min_valid_fraction * have_ref.sum()))
    for t in range(T):
        v = valid[t] & have_ref
        miss = ~valid[t]
        if not miss.any():
            continue
        if v.sum() >= need:
            R, tr = kabsch(ref[v], xyz[t, v])
            out[t, miss] = ref[miss] @ R.T + tr
        elif t > 0 and clouds is not None and clouds[t] is not None and np.isfinite(out[t - 1]).all():
            R, tr = icp(out[t - 1], clouds[t], s)
            out[t, miss] = out[t - 1, miss] @ R.T + tr
        elif t > 0:
            out[t, miss] = out[t - 1, miss]
    # points never valid before: take the first frame where they got a value, backwards
    for t in range(T - 2, -1, -1):
        bad = ~np.isfinite(out[t]).all(axis=1)
        out[t, bad] = out[t + 1, bad]
    return out


def smooth(xyz: np.ndarray, s: LiftSettings, fps: float = 15.0) -> np.ndarray:
    """Savitzky–Golay over time: window ``savgol_window_s``·fps frames (odd, shrunk to the demo's length)."""
    T = xyz.shape[0]
    w = int(round(s.savgol_window_s * fps))
    w = w if w % 2 else w + 1
    w = min(w, T if T % 2 else T - 1)
    if w <= s.savgol_order or not np.isfinite(xyz).all():
        return xyz
    return savgol_filter(xyz, w, s.savgol_order, axis=0)


def lift_tracks(uv: np.ndarray, valid: np.ndarray, depth: np.ndarray, K: np.ndarray, s: LiftSettings,
                masks: np.ndarray | None = None, fps: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """3-D trajectories of one object's tracked pixels.

    ``uv`` (T, P, 2), ``valid`` (T, P), ``depth`` (T, H, W) metres, ``masks`` (T, H, W) bool or None.
    Returns ``(xyz, valid)``: (T, P, 3) float32 metres, complete (invalid points filled by the object's rigid
    motion, then smoothed), and (T, P) bool = tracked, with depth, and not a local outlier.
    """
    T, P, _ = uv.shape
    xyz = np.full((T, P, 3), np.nan)
    ok = valid.copy()
    clouds: list[np.ndarray | None] = [None] * T
    for t in range(T):
        m = masks[t] if masks is not None else None
        if m is not None:
            clouds[t] = masked_cloud(depth[t], m, K, s)
        z = window_depth(depth[t], uv[t], s.depth_window, s.min_depth_m, m)
        ok[t] &= np.isfinite(z)
        if not ok[t].any():
            continue
        pts = backproject(uv[t, ok[t]].astype(np.float64), z[ok[t]].astype(np.float64), K)
        keep = lof_inliers(pts, s)
        idx = np.flatnonzero(ok[t])
        xyz[t, idx] = pts
        ok[t, idx[~keep]] = False
    if not ok.any():
        return np.zeros((T, P, 3), np.float32), ok
    filled = fill_rigid(xyz, ok, s, clouds)
    return smooth(filled, s, fps).astype(np.float32), ok
