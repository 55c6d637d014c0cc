"""The multi-view renders of a category and pixel correspondences between them.

Layout: ``DIR/<category>/<instance>/<view>.npz`` with keys rgb (H,W,3) uint8, depth (H,W) float32, mask (H,W)
bool, K (3,3), cam_to_obj (4,4), xyz_canon (H,W,3) float32 (the seen surface point mapped onto the category's
canonical instance, NaN outside), points_px (P,2) candidate points' pixels (NaN where not visible).

Two pixels match when their canonical points are within ``match_radius_m``: the canonical map gives matches
across views AND across instances of the category.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

KEYS = ("rgb", "mask", "xyz_canon")


class ViewError(ValueError):
    """A multi-view render that cannot be used; names the file and key."""


@dataclass
class View:
    name: str
    instance: str
    rgb: np.ndarray            # (H, W, 3) uint8
    mask: np.ndarray           # (H, W) bool, and xyz_canon finite
    xyz: np.ndarray            # (H, W, 3) float32
    points_px: np.ndarray | None
    depth: np.ndarray | None = None   # (H, W) float32 metres (NaN where no surface)
    K: np.ndarray | None = None       # (3, 3) intrinsics
    _tree: cKDTree | None = None
    _pix: np.ndarray | None = None   # (M, 2) int (v, u) of the object pixels

    @property
    def pixels(self) -> np.ndarray:
        if self._pix is None:
            self._pix = np.argwhere(self.mask)
        return self._pix

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            p = self.pixels
            self._tree = cKDTree(self.xyz[p[:, 0], p[:, 1]])
        return self._tree


def load_view(path: Path) -> View:
    try:
        with np.load(path) as z:
            missing = [k for k in KEYS if k not in z.files]
            if missing:
                raise ViewError(f"{path}: missing key(s) {', '.join(missing)}")
            rgb, mask, xyz = z["rgb"], z["mask"].astype(bool), z["xyz_canon"].astype(np.float32)
            pts = z["points_px"].astype(np.float64) if "points_px" in z.files else None
            depth = z["depth"].astype(np.float32) if "depth" in z.files else None
            K = z["K"].astype(np.float64) if "K" in z.files else None
    except ViewError:
        raise
    except Exception as e:
        raise ViewError(f"{path}: not a readable .npz ({e})") from None
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ViewError(f"{path}: key rgb must be (H,W,3) uint8, got {rgb.shape} {rgb.dtype}")
    if mask.shape != rgb.shape[:2] or xyz.shape != rgb.shape:
        raise ViewError(f"{path}: keys mask {mask.shape} / xyz_canon {xyz.shape} do not match rgb {rgb.shape}")
    if depth is not None and depth.shape != mask.shape:
        raise ViewError(f"{path}: key depth {depth.shape} does not match rgb {rgb.shape}")
    if K is not None and K.shape != (3, 3):
        raise ViewError(f"{path}: key K must be (3,3), got {K.shape}")
    if (depth is None) != (K is None):
        raise ViewError(f"{path}: keys depth and K come together (found only {'depth' if K is None else 'K'})")
    mask = mask & np.isfinite(xyz).all(axis=-1)
    return View(name=path.stem, instance=path.parent.name, rgb=rgb, mask=mask, xyz=xyz, points_px=pts,
                depth=depth, K=K)


def load_category(data: Path, category: str) -> list[View]:
    """All views of ``category`` under ``data`` (``data/<category>/<instance>/<view>.npz``; ``data`` may also be the
    category folder itself)."""
    root = Path(data)
    if (root / category).is_dir():
        root = root / category
    files = sorted(root.glob("*/*.npz"))
    if not files:
        raise ViewError(f"no views found: expected {root}/<instance>/<view>.npz")
    views = [load_view(f) for f in files]
    shapes = {v.rgb.shape for v in views}
    if len(shapes) > 1:
        raise ViewError(f"views under {root} have different sizes {sorted(shapes)}; render them at one size")
    return views


def split_views(views: list[View], held_out: float, seed: int) -> tuple[list[View], list[View]]:
    """Hold out a fraction of each instance's views (at least one view overall when there are two or more)."""
    rng = np.random.default_rng(seed)
    train, test = [], []
    for inst in sorted({v.instance for v in views}):
        vs = [v for v in views if v.instance == inst]
        k = int(round(held_out * len(vs)))
        idx = rng.permutation(len(vs))
        test += [vs[i] for i in idx[:k]]
        train += [vs[i] for i in idx[k:]]
    if not test and len(train) > 1 and held_out > 0:
        test.append(train.pop())
    return train, test


def sample_matches(a: View, b: View, n: int, radius: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` matching pixel pairs ((k, 2) (v, u) in a, (k, 2) in b) whose canonical points are within
    ``radius`` metres."""
    pa = a.pixels
    if len(pa) == 0 or len(b.pixels) == 0:
        return np.zeros((0, 2), int), np.zeros((0, 2), int)
    pick = pa[rng.integers(0, len(pa), n)]
    d, j = b.tree.query(a.xyz[pick[:, 0], pick[:, 1]], distance_upper_bound=radius)
    ok = np.isfinite(d)
    return pick[ok], b.pixels[j[ok]]


def sample_non_matches(a_xyz: np.ndarray, b: View, n_per: int, radius: float,
                       rng: np.random.Generator) -> np.ndarray:
    """For each of k canonical points (k, 3), ``n_per`` pixels of b: object pixels whose canonical point is
    farther than ``radius``, or background pixels. Returns (k, n_per, 2) (v, u)."""
    H, W = b.mask.shape
    k = len(a_xyz)
    v = rng.integers(0, H, (k, n_per))
    u = rng.integers(0, W, (k, n_per))
    obj = b.pixels[rng.integers(0, len(b.pixels), (k, n_per))]
    use_obj = rng.random((k, n_per)) < 0.7
    v = np.where(use_obj, obj[..., 0], v)
    u = np.where(use_obj, obj[..., 1], u)
    far = ~b.mask[v, u] | (np.linalg.norm(np.nan_to_num(b.xyz[v, u], nan=1e3) - a_xyz[:, None, :], axis=-1) > radius)
    # replace near (= would-be matches) by background-or-far resamples: simplest, drop them via a weight
    return np.stack([v, u], -1), far
