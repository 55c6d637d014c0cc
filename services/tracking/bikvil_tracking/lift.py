"""From tracked pixels to 3-D trajectories: depth lookup, outlier removal, gap filling, smoothing.

Pinhole back-projection with depth z at pixel (u, v): ``X = ((u − cx) z / fx, (v − cy) z / fy, z)``.
z is the median of the valid depths (> ``min_depth_m``, inside the object's mask when one is given) in a
(2k+1)² window around the point, which rejects single missing or flying pixels.
"""
from __future__ import annotations

import numpy as np
from pykdtree.kdtree import KDTree
from scipy.signal import savgol_filter
from sklearn.neighbors import LocalOutlierFactor

from bikvil_shared import camera
from bikvil_shared.geometry import kabsch

from .settings import LiftSettings


def backproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points of pixels ``uv`` (N, 2) at depths ``z`` (N,) (``bikvil_shared.camera``)."""
    return camera.backproject(uv, z, K[0, 0], K[1, 1], K[0, 2], K[1, 2])


def window_depth(depth: np.ndarray, uv: np.ndarray, k: int, min_depth: float,
                 mask: np.ndarray | None = None) -> np.ndarray:
    """(N,) median depth around each point (NaN where no valid depth in the window or the point is NaN)."""
    H, W = depth.shape
    fin = np.isfinite(uv).all(axis=1)
    uv = np.where(fin[:, None], uv, 0.0)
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
    has = np.isfinite(win).any(axis=1) & fin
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


class Nearest:
    """Nearest neighbour of query points among ``points`` (N, 3) m: ``query(q) -> (distance m, index)``.
    pykdtree (about twice as fast as scipy's cKDTree on the ICP's 1,500-point clouds; ICP is most of the mask
    propagation's time). Equidistant neighbours may come in another order than cKDTree's."""

    def __init__(self, points: np.ndarray):
        self._tree = KDTree(np.ascontiguousarray(points, np.float64))

    def query(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._tree.query(np.ascontiguousarray(q, np.float64), k=1)


def icp(src: np.ndarray, dst: np.ndarray, s: LiftSettings) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) moving points ``src`` onto the cloud ``dst``: trimmed point-to-point ICP, started by matching
    the centroids (objects may have moved far while unseen)."""
    tree = Nearest(dst)
    R, t = np.eye(3), dst.mean(axis=0) - src.mean(axis=0)
    keep = max(3, int(s.icp_trim * len(src)))
    for _ in range(s.icp_iterations):
        cur = src @ R.T + t
        d, j = tree.query(cur)
        sel = np.argsort(d)[:keep]
        R, t = kabsch(src[sel], dst[j[sel]])
    return R, t


def icp_step(src: np.ndarray, view: np.ndarray, s: LiftSettings,
             guesses: list[tuple[np.ndarray, np.ndarray]] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Frame-to-frame rigid (R, t) of an object whose points ``src`` (its last positions) are seen only partly in
    the masked depth cloud ``view``: every seen pixel is matched to its nearest object point (a partial view
    lies on the object, not the reverse) and the closest ``icp_trim`` of the pairs kept. Started from no
    motion, from each of ``guesses`` (e.g. the last frame's motion) and from matching the centroids; the start
    with the smallest trimmed residual wins."""
    tree = Nearest(src)
    keep = max(3, int(s.icp_trim * len(view)))
    starts = [(np.eye(3), np.zeros(3)), *guesses, (np.eye(3), view.mean(axis=0) - src.mean(axis=0))]
    best = None
    for R, t in starts:
        last = None
        for _ in range(s.icp_iterations):
            d, j = tree.query((view - t) @ R)     # the view in the object's last frame: R^T (x - t)
            sel = np.argsort(d)[:keep]
            pairs = np.stack([sel, j[sel]])
            if last is not None and np.array_equal(pairs, last):
                break                             # the same pairs give the same (R, t): converged, exactly
            last = pairs
            R, t = kabsch(src[pairs[1]], view[sel])
        err = float(np.sort(tree.query((view - t) @ R)[0])[:keep].mean())
        if best is None or err < best[0]:
            best = (err, R, t)
    return best[1], best[2]


def robust_rigid(ref: np.ndarray, cur: np.ndarray, s: LiftSettings, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, t, inliers) with cur ≈ R·ref + t for a rigid body whose tracked points may partly follow an occluder
    (a hand sliding over the object drags optical flow with it). RANSAC over ``rigid_ransac_trials`` point
    triples, scored by the number of points within ``rigid_inlier_m``, then Kabsch refits on the inliers."""
    n = len(ref)
    R, t = kabsch(ref, cur)
    if n < 4 or s.rigid_ransac_trials <= 0:
        return R, t, np.ones(n, bool)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(s.rigid_ransac_trials)])
    Rs, ts = kabsch(ref[idx], cur[idx])                                       # (K, 3, 3), (K, 3)
    res = np.linalg.norm(np.einsum("kij,nj->kni", Rs, ref) + ts[:, None] - cur, axis=-1)
    cand = np.vstack([res < s.rigid_inlier_m,
                      (np.linalg.norm(ref @ R.T + t - cur, axis=1) < s.rigid_inlier_m)[None]])
    inl = cand[np.argmax(cand.sum(axis=1))]
    for _ in range(2):
        if inl.sum() < 3:
            return R, t, np.ones(n, bool)
        R, t = kabsch(ref[inl], cur[inl])
        inl = np.linalg.norm(ref @ R.T + t - cur, axis=1) < s.rigid_inlier_m
    return R, t, inl


def _last_motion(out: np.ndarray, t: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The rigid motion from frame t-2 to t-1 of ``out`` (T, P, 3) as a constant-velocity start for ICP
    (empty before frame 2 or with fewer than 3 points known in both)."""
    if t < 2:
        return []
    both = np.isfinite(out[t - 2]).all(axis=1) & np.isfinite(out[t - 1]).all(axis=1)
    return [kabsch(out[t - 2, both], out[t - 1, both])] if both.sum() >= 3 else []


def rigid_tracks(xyz: np.ndarray, valid: np.ndarray, s: LiftSettings,
                 clouds: list[np.ndarray | None] | None = None,
                 hidden0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """An object's points moved by its robust rigid motion: for frame t, (R, t) from the reference positions of
    the points valid at t (their first valid position) to their positions at t (:func:`robust_rigid`). With
    ``rigid_replace`` every point becomes R · reference + t (rigid objects; points dragged off the object by an
    occluder are corrected), otherwise only invalid ones are filled. With too few valid points, (R, t) comes
    from ICP of the previous frame's points to the object's masked depth cloud ``clouds[t]`` (when it shows at
    least ``icp_min_seen`` of what frame 0 showed; motions that move no point by ``icp_still_m`` are ICP noise and
    dropped); otherwise the previous frame's positions are kept. ``hidden0`` (P, 3): frame-0 positions of points
    never seen (registered from another demo but hidden in this view; NaN for the others): they are not used to
    estimate the motion but follow it. Returns (positions (T, P, 3), valid and a rigid inlier (T, P))."""
    T, P, _ = xyz.shape
    out, ok = xyz.copy(), valid.copy()
    rng = np.random.default_rng(0)
    ref = np.full((P, 3), np.nan)
    for t in range(T):  # reference = first valid position of each point
        new = valid[t] & ~np.isfinite(ref).all(axis=1)
        ref[new] = xyz[t, new]
    need = max(3, int(s.min_valid_fraction * np.isfinite(ref).all(axis=1).sum()))
    if hidden0 is not None:
        put0 = ~np.isfinite(ref).all(axis=1) & np.isfinite(hidden0).all(axis=1)
        ref[put0] = hidden0[put0]
        out[0, put0] = hidden0[put0]
    have_ref = np.isfinite(ref).all(axis=1)
    seen0 = len(clouds[0]) if clouds is not None and clouds[0] is not None else 0   # depth pixels seen in frame 0
    for t in range(T):
        v = valid[t] & have_ref
        miss = ~valid[t]
        if not miss.any() and not s.rigid_replace:
            continue
        if v.sum() >= need:
            R, tr, inl = robust_rigid(ref[v], xyz[t, v], s, rng)
            ok[t, np.flatnonzero(v)[~inl]] = False
            put = have_ref if s.rigid_replace else miss
            out[t, put] = ref[put] @ R.T + tr
        elif (t > 0 and clouds is not None and clouds[t] is not None and np.isfinite(out[t - 1]).all(1).sum() >= 3
              and len(clouds[t]) >= s.icp_min_seen * seen0):
            known = np.isfinite(out[t - 1]).all(axis=1)
            R, tr = icp_step(out[t - 1, known], clouds[t], s, _last_motion(out, t))
            if np.linalg.norm(out[t - 1, known] @ R.T + tr - out[t - 1, known], axis=1).max() < s.icp_still_m:
                R, tr = np.eye(3), np.zeros(3)   # below ICP's noise on a partial view: the object stays put
            put = known if s.rigid_replace else miss & known
            out[t, put] = out[t - 1, put] @ R.T + tr
        elif t > 0:
            put = slice(None) if s.rigid_replace else miss
            out[t, put] = out[t - 1, put]
    # points never valid before: take the first frame where they got a value, backwards
    for t in range(T - 2, -1, -1):
        bad = ~np.isfinite(out[t]).all(axis=1)
        out[t, bad] = out[t + 1, bad]
    return out, ok


def fill_rigid(xyz: np.ndarray, valid: np.ndarray, s: LiftSettings,
               clouds: list[np.ndarray | None] | None = None) -> np.ndarray:
    """:func:`rigid_tracks` positions (invalid points filled, or all points rigid with ``rigid_replace``)."""
    return rigid_tracks(xyz, valid, s, clouds)[0]


def smooth(xyz: np.ndarray, s: LiftSettings, fps: float = 15.0) -> np.ndarray:
    """Savitzky–Golay over time: window ``savgol_window_s``·fps frames (odd, shrunk to the demo's length)."""
    T = xyz.shape[0]
    w = int(round(s.savgol_window_s * fps))
    w = w if w % 2 else w + 1
    w = min(w, T if T % 2 else T - 1)
    if w <= s.savgol_order or not np.isfinite(xyz).all():
        return xyz
    return savgol_filter(xyz, w, s.savgol_order, axis=0)


def depth_agreement(pts: np.ndarray, depth: np.ndarray, K: np.ndarray, tol: float, min_depth: float,
                    mask: np.ndarray | None = None) -> int:
    """How well an object's points ``pts`` (P, 3) camera frame fit the observed ``depth``: points whose pixel
    (inside the object's ``mask`` when given: not on the hand) shows depth within ``tol`` of theirs, minus points
    whose pixel shows a surface behind them (they would be seen there); points behind a nearer surface
    (occluded, e.g. by the hand) count for neither."""
    H, W = depth.shape
    z = pts[:, 2]
    ok = np.isfinite(pts).all(axis=1) & (z > 1e-3)
    u = np.round(K[0, 0] * pts[ok, 0] / z[ok] + K[0, 2]).astype(np.int64)
    v = np.round(K[1, 1] * pts[ok, 1] / z[ok] + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    d = depth[v[inside], u[inside]]
    zz = z[ok][inside]
    seen = d > min_depth
    own = mask[v[inside], u[inside]] if mask is not None else True
    return int((seen & own & (np.abs(d - zz) <= tol)).sum() - (seen & (d > zz + tol)).sum())


def fuse_poses(xyz: np.ndarray, poses: list[tuple[np.ndarray, np.ndarray] | None], depth: np.ndarray,
               K: np.ndarray, tol: float, min_depth: float, masks: np.ndarray | None = None,
               margin: float = 0.1, ruled: list[bool] | None = None) -> np.ndarray:
    """Two estimates of an object's points per frame, the one that fits the depth better kept
    (:func:`depth_agreement`, inside the object's ``masks``): ``xyz[t]`` (from its tracked points) or the
    object's pose ``poses[t]`` (frame 0 → t, e.g. of its propagated mask, :mod:`.propagate`) applied to
    ``xyz[0]``; the pose wins only by more than ``margin`` × the number of points (a flat or round object fits
    its depth while sliding: then the tracked points decide); in the frames where ``ruled[t]`` (a prior of
    :mod:`.held` chose the pose: held by a hand's keypoints, or still) the pose is kept outright."""
    out = xyz.copy()
    for t in range(1, len(xyz)):
        if poses[t] is None:
            continue
        R, tr = poses[t]
        alt = xyz[0] @ R.T + tr
        m = masks[t] if masks is not None else None
        if ruled is not None and ruled[t]:
            out[t] = alt
        elif depth_agreement(alt, depth[t], K, tol, min_depth, m) > depth_agreement(xyz[t], depth[t], K, tol,
                                                                                   min_depth, m) + margin * len(alt):
            out[t] = alt
    return out


def lift_tracks(uv: np.ndarray, valid: np.ndarray, depth: np.ndarray, K: np.ndarray, s: LiftSettings,
                masks: np.ndarray | None = None, fps: float = 15.0,
                hidden0: np.ndarray | None = None,
                poses: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
                fuse_tol: float = 0.012, ruled: list[bool] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """3-D trajectories of one object's tracked pixels.

    ``uv`` (T, P, 2), ``valid`` (T, P), ``depth`` (T, H, W) metres, ``masks`` (T, H, W) bool or None;
    ``hidden0`` (P, 3) or None: frame-0 positions of points without a pixel, moved with the object;
    ``poses``: per frame the object's rigid pose (frame 0 → t) by another estimate (None entries: none),
    fused by depth agreement within ``fuse_tol`` (:func:`fuse_poses`; ``ruled``: frames where the pose is kept).
    Returns ``(xyz, valid)``: (T, P, 3) float32 metres, complete (moved by the object's robust rigid motion,
    then smoothed), and (T, P) bool = tracked, with depth, not a local outlier and a rigid inlier.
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
    filled, ok = rigid_tracks(xyz, ok, s, clouds, hidden0)
    if poses is not None:
        filled = fuse_poses(filled, poses, depth, K, fuse_tol, s.min_depth_m, masks, s.fuse_margin, ruled)
    return smooth(filled, s, fps).astype(np.float32), ok
