"""The silhouette a moved object model casts in a depth image, pixels assigned to the object that predicts them best,
and the small ICP correction of a pose (:mod:`.propagate`). Camera frame, metres, pinhole ``K``."""
from __future__ import annotations

import cv2
import numpy as np

from bikvil_shared.geometry import kabsch

from .held import Pose
from .lift import Nearest


def predicted_depth(points: np.ndarray, K: np.ndarray, shape: tuple[int, int], grow_px: int) -> np.ndarray:
    """(H, W) float32 depth of ``points`` (N, 3) camera frame seen by the pinhole ``K``: the nearest point per
    pixel (z-buffer); a pixel no point hits takes the mean depth of the hit pixels within ``grow_px`` (a
    min filter would put a slanted surface too near); inf farther away."""
    H, W = shape
    z = points[:, 2]
    front = z > 1e-3
    u = np.round(K[0, 0] * points[front, 0] / z[front] + K[0, 2]).astype(np.int64)
    v = np.round(K[1, 1] * points[front, 1] / z[front] + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    zb = np.full(H * W, np.inf, np.float32)
    np.minimum.at(zb, v[inside] * W + u[inside], z[front][inside].astype(np.float32))
    zb = zb.reshape(H, W)
    if grow_px > 0:                          # empty pixels near projected ones: the mean depth of those
        seen = np.isfinite(zb)
        k = (2 * grow_px + 1,) * 2
        num = cv2.boxFilter(np.where(seen, zb, 0).astype(np.float32), -1, k, normalize=False)
        cnt = cv2.boxFilter(seen.astype(np.float32), -1, k, normalize=False)
        fill = ~seen & (cnt > 0)
        zb[fill] = num[fill] / cnt[fill]
    return zb


def assign_pixels(depth: np.ndarray, zpred: list[np.ndarray], candidate: list[np.ndarray], tol: float
                  ) -> np.ndarray:
    """(H, W) uint8 ids: pixel → object i+1 whose predicted depth ``zpred[i]`` is nearest to the observed
    ``depth`` there, when within ``tol`` and the pixel is a ``candidate[i]`` of that object; 0 elsewhere."""
    out = np.zeros(depth.shape, np.uint8)
    if not zpred:
        return out
    res = np.stack([np.where(c, np.abs(depth - z), np.inf) for z, c in zip(zpred, candidate)])  # (N, H, W)
    best = np.argmin(res, axis=0)
    ok = np.take_along_axis(res, best[None], 0)[0] <= tol
    out[ok] = best[ok] + 1
    return out


def refine_icp(model: np.ndarray, view: np.ndarray, iterations: int, trim: float) -> Pose:
    """Small correction (R, t) with view ≈ R · model + t: trimmed point-to-point ICP from no motion, every seen
    point ``view`` matched to its nearest ``model`` point (a partial view lies on the object)."""
    tree = Nearest(model)
    R, t = np.eye(3), np.zeros(3)
    keep = max(3, int(trim * len(view)))
    for _ in range(iterations):
        d, j = tree.query((view - t) @ R)
        sel = np.argsort(d)[:keep]
        R, t = kabsch(model[j[sel]], view[sel])
    return R, t
