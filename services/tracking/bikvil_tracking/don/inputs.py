"""Network inputs: the object cropped out of an RGB-D image and resized to a fixed square, with depth normals.

Channels (C = 7): RGB inside the mask (normalised, 0 outside), the surface normal n = ∂X/∂u × ∂X/∂v of the
back-projected depth X (camera frame, unit, facing the camera, 0 outside the mask), and the mask itself.
Depth normals let the network tell surfaces apart on textureless synthetic objects; the crop (the mask's bounding
square × ``margin``) gives a thin spoon as many pixels as a plate.

A :class:`Crop` maps between image pixels (u, v) and crop pixels: crop pixel (i, j) (row, column) samples the image
at v = cv + (i + ½ − S/2)·side/S, u = cu + (j + ½ − S/2)·side/S (nearest neighbour).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHANNELS = 7
MEAN, STD = 0.5, 0.25


@dataclass(frozen=True)
class Crop:
    cv: float      #: crop centre row in the image
    cu: float      #: crop centre column
    side: float    #: crop side in image pixels
    size: int      #: crop side in crop pixels (S)

    def index(self, H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(S, S) image rows, columns and an inside-image flag of every crop pixel."""
        g = (np.arange(self.size) + 0.5 - self.size / 2) * self.side / self.size
        vi = np.floor(self.cv + g + 0.5).astype(int)[:, None].repeat(self.size, 1)
        ui = np.floor(self.cu + g + 0.5).astype(int)[None, :].repeat(self.size, 0)
        ok = (vi >= 0) & (vi < H) & (ui >= 0) & (ui < W)
        return np.clip(vi, 0, H - 1), np.clip(ui, 0, W - 1), ok

    def to_crop(self, uv: np.ndarray) -> np.ndarray:
        """Image (u, v) (..., 2) → crop (u, v) (continuous, same convention)."""
        k = self.size / self.side
        return np.stack([(uv[..., 0] - self.cu) * k + self.size / 2 - 0.5,
                         (uv[..., 1] - self.cv) * k + self.size / 2 - 0.5], -1)

    def from_crop_index(self, v: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image rows/columns (any shape, int) → nearest crop rows/columns and an inside-crop flag."""
        k = self.size / self.side
        i = np.floor((v - self.cv) * k + self.size / 2).astype(int)
        j = np.floor((u - self.cu) * k + self.size / 2).astype(int)
        ok = (i >= 0) & (i < self.size) & (j >= 0) & (j < self.size)
        return np.clip(i, 0, self.size - 1), np.clip(j, 0, self.size - 1), ok


def mask_crop(mask: np.ndarray, size: int, margin: float = 1.15, jitter: float = 0.0,
              rng: np.random.Generator | None = None) -> Crop:
    """The square around ``mask``'s bounding box (side × ``margin``); ``jitter`` > 0 randomly scales it by up to
    ±jitter and shifts it by up to jitter·side (training augmentation)."""
    v, u = np.nonzero(mask)
    if len(v) == 0:
        H, W = mask.shape
        return Crop(H / 2 - 0.5, W / 2 - 0.5, float(max(H, W)), size)
    cv, cu = (v.min() + v.max()) / 2, (u.min() + u.max()) / 2
    side = max(v.max() - v.min() + 1, u.max() - u.min() + 1, 4) * margin
    if jitter > 0 and rng is not None:
        side *= 1 + rng.uniform(-jitter, jitter)
        cv += rng.uniform(-jitter, jitter) * side / 2
        cu += rng.uniform(-jitter, jitter) * side / 2
    return Crop(float(cv), float(cu), float(side), size)


def _derivative(X: np.ndarray, axis: int) -> np.ndarray:
    """Central difference of X along ``axis``, one-sided where a neighbour is missing (NaN) — the mask border."""
    fwd = np.diff(X, axis=axis, append=np.nan)
    bwd = np.diff(X, axis=axis, prepend=np.nan)
    c = (fwd + bwd) / 2
    return np.where(np.isfinite(c), c, np.where(np.isfinite(fwd), fwd, np.nan_to_num(bwd)))


def depth_normals(depth: np.ndarray, K: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit camera-frame normals of the depth inside ``mask`` (0 elsewhere and where undefined)."""
    H, W = depth.shape
    z = np.where(mask & np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    X = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)
    du, dv = _derivative(X, 1), _derivative(X, 0)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), 0.0)
    n = np.where((n * X).sum(-1, keepdims=True) > 0, -n, n)       # face the camera
    n[~np.isfinite(z)] = 0.0
    return np.nan_to_num(n).astype(np.float32)


def crop_input(rgb: np.ndarray, normals: np.ndarray | None, mask: np.ndarray, crop: Crop) -> np.ndarray:
    """(C, S, S) float32 network input of the cropped object (see the module docstring); ``normals`` (H, W, 3)
    from :func:`depth_normals` (None: zero normal channels)."""
    H, W = mask.shape
    vi, ui, ok = crop.index(H, W)
    m = mask[vi, ui] & ok
    x = np.zeros((CHANNELS, crop.size, crop.size), np.float32)
    x[:3] = np.where(m[..., None], (rgb[vi, ui].astype(np.float32) / 255.0 - MEAN) / STD, 0.0).transpose(2, 0, 1)
    if normals is not None:
        n = normals
        x[3:6] = np.where(m[..., None], n[vi, ui], 0.0).transpose(2, 0, 1)
    x[6] = m
    return x
