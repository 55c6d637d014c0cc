"""Registering the first demo's points of an object onto the same object in a later demo, without descriptors.

Both views are partial and come from different cameras, and the object is another instance of its category, so
plain ICP started at the centroids settles where the two *visible* sides overlap best: it keeps the object's
orientation relative to the camera and misses a turn of the object on the table (a kettle turned by 30° came
out turned by 0°). Objects stand on the table, so the turn that matters is a yaw about the table normal n:

1. each view is put in a table frame (rows ``x, y, n``; x is the camera's x projected onto the table);
2. the object's footprint on the table gives an axis when it has one: the direction θ* of its largest width
   w(θ) = max p·d(θ) − min p·d(θ) (robust percentiles), e.g. a kettle's spout–handle line. It counts only when
   w(θ*) ≥ ``ratio`` × median_θ w(θ) in both views and no direction 20° or more away comes within 2 % of it; a
   round cup has no such axis (its turn is not observable), nor has a box (its two diagonals tie);
3. with an axis in both views the yaw aligns the axes, both ways (Δθ and Δθ + π); the translation for each yaw
   comes from trimmed ICP with the yaw held; the one with the smaller trimmed residual wins;
4. without one: plain trimmed ICP from the centroids (the orientation relative to the camera is kept).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from bikvil_shared.geometry import rotation_about

from .lift import icp
from .settings import DonSettings, LiftSettings


def table_frame(up: np.ndarray) -> np.ndarray:
    """(3, 3) rows x, y, n: camera-frame axes of a frame whose z is the table normal ``up``."""
    n = np.asarray(up, float) / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(x) < 1e-6:  # camera looking along its x axis at the table: any x will do
        x = np.array([0.0, 1.0, 0.0]) - n[1] * n
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(n, x), n])


#: a second direction at least this far (rad) from the widest one, as wide within TIE, makes the axis ambiguous
TIE_APART = np.deg2rad(20.0)
TIE = 0.02


def footprint_axis(xy: np.ndarray, ratio: float, n_dirs: int = 180, q: float = 1.0) -> float | None:
    """Direction (rad, in [0, π)) of the largest width of the points ``xy`` (N, 2), or None when there is no
    distinct axis: that width is less than ``ratio`` × the median width over directions, or a direction
    ``TIE_APART`` away is as wide within ``TIE``. Widths between the ``q`` and 100 − ``q`` percentiles, so a
    few flying pixels do not make an axis."""
    if len(xy) < 10:
        return None
    th = np.linspace(0.0, np.pi, n_dirs, endpoint=False)
    p = xy @ np.stack([np.cos(th), np.sin(th)])
    lo, hi = np.percentile(p, [q, 100.0 - q], axis=0)
    w = hi - lo
    k = int(np.argmax(w))
    apart = np.abs((th - th[k] + np.pi / 2) % np.pi - np.pi / 2) >= TIE_APART
    if w[k] < ratio * float(np.median(w)) or (w[apart] >= (1 - TIE) * w[k]).any():
        return None
    return float(th[k])


def footprint_features(pts: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(largest, smallest footprint width, height extent) of points in a table frame (rows x, y, n), 2–98 %."""
    q = (pts - pts.mean(axis=0)) @ frame.T
    xy = q[:, :2] - q[:, :2].mean(axis=0)
    _, _, Vt = np.linalg.svd(xy, full_matrices=False)
    p = xy @ Vt.T
    lo, hi = np.percentile(p, [2, 98], axis=0)
    zl, zh = np.percentile(q[:, 2], [2, 98])
    w = np.sort(hi - lo)[::-1]
    return np.array([w[0], w[1], zh - zl])


def footprint_ratio(f_view: np.ndarray, f_ref: np.ndarray, scale_range: float) -> float:
    """Geometric mean ratio √((w₁ᵛ + ε)(w₂ᵛ + ε) / ((w₁ʳ + ε)(w₂ʳ + ε))) of two footprints' widths
    (:func:`footprint_features`, ε = 1 cm), clipped to 1 ± ``scale_range``."""
    r = np.exp(np.log((f_view[:2] + 0.01) / (f_ref[:2] + 0.01)).mean())
    return float(np.clip(r, 1 - scale_range, 1 + scale_range))


def instance_scale(src: np.ndarray, src_up: np.ndarray | None, dst: np.ndarray, dst_up: np.ndarray | None,
                   scale_range: float, dead_band: float = 0.0) -> np.ndarray:
    """S (3×3, about the centroid of ``src``): the first demo's points scaled to the instance seen in ``dst`` —
    along the table by the ratio of the footprint widths (:func:`footprint_ratio`), along the table normal by the ratio of the height
    extents; each clipped to 1 ± ``scale_range`` (0 or no table normal: the identity), and 1 while the
    footprint ratio is within 1 ± ``dead_band`` (partial views: another object hiding part of a rim changes the
    footprint by a few per cent). A larger plate of the same category then carries the points over all of it,
    as descriptors would."""
    if scale_range <= 0 or src_up is None or dst_up is None:
        return np.eye(3)
    A = table_frame(src_up)
    fs, fd = footprint_features(src, A), footprint_features(dst, table_frame(dst_up))
    sxy = footprint_ratio(fd, fs, scale_range)
    if abs(np.log(sxy)) <= np.log1p(dead_band):
        return np.eye(3)
    sz = float(np.clip((fd[2] + 0.005) / (fs[2] + 0.005), 1 - scale_range, 1 + scale_range))
    return A.T @ np.diag([sxy, sxy, sz]) @ A


def _icp_translation(src: np.ndarray, dst: np.ndarray, R: np.ndarray, s: LiftSettings
                     ) -> tuple[np.ndarray, float]:
    """Translation t of trimmed ICP with the rotation R held; returns t and the trimmed mean residual (m)."""
    tree = cKDTree(dst)
    keep = max(3, int(s.icp_trim * len(src)))
    rs = src @ R.T
    t = dst.mean(axis=0) - rs.mean(axis=0)
    for _ in range(s.icp_iterations):
        d, j = tree.query(rs + t)
        sel = np.argsort(d)[:keep]
        t = t + (dst[j[sel]] - (rs[sel] + t)).mean(axis=0)
    d, _ = tree.query(rs + t)
    return t, float(np.sort(d)[:keep].mean())


def register(src: np.ndarray, src_up: np.ndarray | None, dst: np.ndarray, dst_up: np.ndarray | None,
             lift: LiftSettings, don: DonSettings) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) with dst ≈ R src + t: the first demo's points ``src`` (camera of that demo, table normal
    ``src_up``) onto the cloud ``dst`` of a later demo (its camera, table normal ``dst_up``); see the module."""
    if src_up is None or dst_up is None or don.fallback_axis_ratio <= 0:
        return icp(src, dst, lift)
    A, B = table_frame(src_up), table_frame(dst_up)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    s_t, d_t = (src - cs) @ A.T, (dst - cd) @ B.T
    a_src = footprint_axis(s_t[:, :2], don.fallback_axis_ratio)
    a_dst = footprint_axis(d_t[:, :2], don.fallback_axis_ratio)
    if a_src is None or a_dst is None:
        return icp(src, dst, lift)
    best = None
    for yaw in (a_dst - a_src, a_dst - a_src + np.pi):
        Rz = rotation_about([0.0, 0.0, 1.0], yaw)
        t, res = _icp_translation(s_t, d_t, Rz, lift)
        if best is None or res < best[0]:
            best = (res, Rz, t)
    _, Rz, t = best
    R = B.T @ Rz @ A                                   # x_dst = Bᵀ (Rz A (x − cs) + t) + cd
    return R, B.T @ t + cd - R @ cs
