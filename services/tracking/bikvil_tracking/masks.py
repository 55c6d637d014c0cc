"""Object masks without labels: the table plane from depth, 3-D clusters above it, identities over time.

1. Table plane (RANSAC on frame 0): plane n·X + d = 0 through three random points; keep the plane with the
   most points within ``plane_inlier_m``; refine by least squares (SVD) on its inliers; orient n towards the camera.
2. Per frame, pixels whose 3-D point lies more than ``min_height_m`` above the plane are clustered in 3-D
   (DBSCAN, radius ``cluster_eps_m`` but at least ``cluster_eps_spacing`` grid spacings on the table) on a
   strided grid; every above-plane pixel takes the label of its nearest clustered grid point.
   Hand pixels (skin, :mod:`.handmask`) are taken out first, so an arm holding an object falls apart from it.
   What a cluster encloses in the image is filled (flat middles of plates and trays; not a hand lying on them,
   nor the table seen through a handle: a hole farther than ``fill_max_behind_m`` behind the object around it).
   Clusters touching the image border are taken for the demonstrator's arms and skipped.
   Flat objects (a table mat, 3 mm): when frame 0 shows fewer clusters than the bundle lists, the pixels more
   than ``flat_height_m`` above the plane are clustered too, and a low cluster that the clusters above
   ``min_height_m`` cover less than half of is a flat object, kept without them (:func:`split_flat`: a banana
   lying on a mat gives the mat and the banana).
3. Identity: in frame 0 the N largest clusters become the N objects of the bundle's list, ordered left to right
   in the image, flat objects after the others (the bundle lists objects so: a banana lying on a mat has the
   mat's column); afterwards each object takes the cluster whose 3-D
   centroid is nearest to its previous centroid (Hungarian assignment), so identities survive motion.

A SAM checkpoint (``sam_checkpoint``) replaces step 2 by Segment Anything (package ``segment_anything``), prompted
with the cluster centroids; it is loaded on first use and says clearly what is missing.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from sklearn.cluster import DBSCAN

from .handmask import touches_border
from .settings import MaskSettings


class MaskError(ValueError):
    """Masks could not be made; the message says which demo and frame."""


def depth_points(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) camera-frame point of every pixel (z = 0 where depth is missing)."""
    H, W = depth.shape
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    z = depth.astype(np.float64)
    return np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=-1)


def fit_plane(pts: np.ndarray, s: MaskSettings, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """RANSAC plane (n, d), n unit and pointing to the camera (the camera centre, the origin, on the plane's
    positive side: n·(0 − centroid) > 0, for a camera looking down at the table or level with it), on points (N, 3)."""
    if len(pts) < 3:
        raise MaskError("fewer than 3 depth points: cannot fit the table plane")
    best, best_n = None, -1
    for _ in range(s.plane_iterations):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        cnt = int((np.abs(pts @ n - n @ a) < s.plane_inlier_m).sum())
        if cnt > best_n:
            best, best_n = (n, -n @ a), cnt
    if best is None:
        raise MaskError("depth points are degenerate (collinear): cannot fit the table plane")
    n, d = best
    inl = pts[np.abs(pts @ n + d) < s.plane_inlier_m]
    cen = inl.mean(axis=0)
    n = np.linalg.svd(inl - cen, full_matrices=False)[2][-1]
    if n @ cen > 0:
        n = -n
    return n, float(-n @ cen)


def table_normal(depth: np.ndarray, K: np.ndarray, background: np.ndarray, s: MaskSettings) -> np.ndarray | None:
    """Unit normal (3,) of the table plane seen in ``depth`` where ``background`` (no object) holds, pointing to
    the camera; None when too little of it is seen."""
    X = depth_points(depth, K)
    ok = background & (depth > 0) & (depth < s.max_depth_m)
    step = max(1, int(np.sqrt(ok.sum() / 20000)))
    pts = X[::step, ::step][ok[::step, ::step]]
    if len(pts) < 100:
        return None
    return fit_plane(pts, s, np.random.default_rng(0))[0]


def fill_enclosed(mask: np.ndarray, depth: np.ndarray | None = None, max_behind_m: float = 0.0) -> np.ndarray:
    """The mask with everything inside its outer contours filled — except, given ``depth`` (m) and
    ``max_behind_m`` > 0, a hole whose median depth lies more than that behind the median depth of the mask's
    pixels bordering it: background seen through the object (a kettle handle's loop), not its flat middle."""
    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(out, cs, -1, 1, thickness=-1)
    holes = out.astype(bool) & ~mask
    if depth is None or max_behind_m <= 0 or not holes.any():
        return holes | mask
    n, lab = cv2.connectedComponents(holes.astype(np.uint8), connectivity=4)
    ring = np.ones((5, 5), np.uint8)
    for k in range(1, n):
        hole = lab == k
        z = depth[hole]
        z = z[z > 0]
        rim = cv2.dilate(hole.astype(np.uint8), ring).astype(bool) & mask
        zr = depth[rim]
        zr = zr[zr > 0]
        if len(z) and len(zr) and np.median(z) > np.median(zr) + max_behind_m:
            holes[hole] = False
    return holes | mask


def split_flat(low: list[np.ndarray], high: list[np.ndarray], min_pixels: int) -> list[np.ndarray]:
    """Flat objects among ``low`` (clusters above a low height, (H, W) bool) given ``high`` (above the height
    objects standing up rise to): a low cluster that the high clusters inside it cover less than half of is a
    flat object, returned without them when at least ``min_pixels`` remain."""
    out = []
    for c in low:
        inside = [h for h in high if (h & c).sum() > 0.5 * h.sum()]
        cover = np.logical_or.reduce(inside) & c if inside else np.zeros_like(c)
        if cover.sum() < 0.5 * c.sum():
            rest = c & ~cover
            if rest.sum() >= min_pixels:
                out.append(rest)
    return out


class DepthSegmenter:
    """Labels objects frame by frame (call :meth:`segment` in time order)."""

    def __init__(self, K: np.ndarray, objects: list[str], s: MaskSettings, seed: int = 0):
        self.K, self.objects, self.s = K, list(objects), s
        self.rng = np.random.default_rng(seed)
        self.plane: tuple[np.ndarray, float] | None = None
        self.prev: np.ndarray | None = None  # (N, 3) centroids of the objects in the previous frame

    def _clusters(self, depth: np.ndarray, exclude: np.ndarray | None = None
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
        s = self.s
        X = depth_points(depth, self.K)
        valid = (depth > 0) & (depth < s.max_depth_m)
        if self.plane is None:
            sub = X[::4, ::4][valid[::4, ::4]]
            self.plane = fit_plane(sub, s, self.rng)
        n, d = self.plane
        above = valid & ((X @ n + d) > s.min_height_m)
        if exclude is not None:          # hand pixels: the arm falls apart from the object it holds
            above &= ~exclude
        stride = s.stride if s.stride > 0 else max(1, depth.shape[1] // 320)
        grid = np.zeros_like(above)
        grid[::stride, ::stride] = True
        gv, gu = np.nonzero(above & grid)
        labels_img = np.zeros(depth.shape, np.int32)
        if len(gv) < s.cluster_min_points:
            return labels_img, []
        g = X[gv, gu]
        # the grid spacing in metres grows with depth and stride: keep a few grid neighbours inside eps
        # (a slanted table stretches it by 1 / cos of the angle between the viewing ray and the table normal)
        ray = np.median(g, axis=0)
        cos = max(abs(float(n @ ray)) / float(np.linalg.norm(ray)), 0.3)
        spacing = stride * float(ray[2]) / self.K[0, 0] / cos
        eps = max(s.cluster_eps_m, s.cluster_eps_spacing * spacing)
        lab = DBSCAN(eps=eps, min_samples=s.cluster_min_points).fit_predict(g)
        keep = lab >= 0
        if not keep.any():
            return labels_img, []
        av, au = np.nonzero(above)
        dist, nn = cKDTree(g[keep]).query(X[av, au], distance_upper_bound=2 * eps)
        hit = np.isfinite(dist)
        labels_img[av[hit], au[hit]] = lab[keep][nn[hit]] + 1
        ids, counts = np.unique(labels_img[labels_img > 0], return_counts=True)
        clusters = [labels_img == i for i, c in zip(ids, counts) if c >= s.min_cluster_pixels]
        if s.fill_holes:
            clusters = [fill_enclosed(c, depth, s.fill_max_behind_m) for c in clusters]
            if exclude is not None:      # a hand lying on a plate is enclosed by it, not part of it
                clusters = [c & ~exclude for c in clusters]
        if s.skip_border_clusters:
            clusters = [c for c in clusters if not touches_border(c)]
        return labels_img, clusters

    def _flat(self, depth: np.ndarray, exclude: np.ndarray | None, high: list[np.ndarray]) -> list[np.ndarray]:
        """Flat objects of this frame (:func:`split_flat` of the clusters above ``flat_height_m``)."""
        low = DepthSegmenter(self.K, [], dataclasses.replace(self.s, min_height_m=self.s.flat_height_m))
        low.plane = self.plane
        return split_flat(low._clusters(depth, exclude)[1], high, self.s.min_cluster_pixels)

    def segment(self, depth: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
        """(H, W) uint8 object ids for one frame (0 = background, i = objects[i-1]); ``exclude`` (H, W) bool:
        pixels taken out before clustering (the hands, :func:`.handmask.skin_mask`)."""
        _, clusters = self._clusters(depth, exclude)
        flat = 0
        if self.prev is None and len(clusters) < len(self.objects) and self.s.flat_height_m > 0:
            flats = self._flat(depth, exclude, clusters)
            clusters, flat = clusters + flats, len(flats)
        out = np.zeros(depth.shape, np.uint8)
        if not clusters:
            return out
        X = depth_points(depth, self.K)
        cents = np.array([X[c].mean(axis=0) for c in clusters])
        N = len(self.objects)
        if self.prev is None:
            if len(clusters) < N:
                raise MaskError(f"frame 0: found {len(clusters)} objects above the table, the bundle lists {N}")
            big = np.argsort([-c.sum() for c in clusters])[:N]
            standing = len(clusters) - flat             # left to right, the flat ones (mats) after the others
            order = sorted(big, key=lambda i: (i >= standing, np.nonzero(clusters[i])[1].mean()))
            self.prev = cents[order]
            for k, i in enumerate(order):
                out[clusters[i]] = k + 1
            return out
        cost = np.linalg.norm(self.prev[:, None, :] - cents[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols):
            out[clusters[c]] = r + 1
            self.prev[r] = cents[c]
        return out


def segment_demo(depth: np.ndarray, K: np.ndarray, objects: list[str], s: MaskSettings,
                 rgb: np.ndarray | None = None) -> np.ndarray:
    """(T, H, W) uint8 object ids for a whole demo (SAM when configured, else depth clustering)."""
    seg = DepthSegmenter(K, objects, s)
    out = np.zeros(depth.shape, np.uint8)
    sam = None
    if s.sam_checkpoint:
        from .sam import SamMasks
        sam = SamMasks(s.sam_checkpoint, s.sam_model_type)
    for t in range(depth.shape[0]):
        try:
            out[t] = seg.segment(depth[t])
        except MaskError as e:
            raise MaskError(f"{e} (frame {t})") from None
        if sam is not None and rgb is not None:
            out[t] = sam.refine(rgb[t], out[t])
    return out


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    u = np.logical_or(a, b).sum()
    return 1.0 if u == 0 else float(np.logical_and(a, b).sum() / u)
