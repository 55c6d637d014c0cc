"""Mask propagation at a working resolution below the camera's (speed), its masks brought back to full size.

The propagation's cost grows with the pixels (silhouettes, dilations, the hands' and objects' ICP clouds); its
settings are in pixels at 320 px width and scaled with the image, so the same demo at a fraction of the width
gives the same propagation at a fraction of the cost. The frames are reduced by an integer factor k
(``scale_factor``):

- colour: the mean of each k×k block (the skin colour and the flow see an anti-aliased image);
- depth: every k-th pixel from the first (no mixing of depths across an object's edge); the intrinsics follow
  that sampling, u' = u / k: fx' = fx / k, cx' = cx / k (and the same in v);
- flow: the full-resolution pair flows tracking computes anyway (:class:`.flow.PairFlows`, shared with the
  points), taken every k-th pixel and divided by k (px of the small image); DIS's medium preset at 640 px
  width stops at half resolution, so at k = 2 nothing is lost;

and the object ids (T, h, w) come back as (T, H, W) by repeating each pixel k×k (edge pixels beyond the blocks
take the last block's value). The poses the propagation returns are 3-D (frame-0 camera → frame t) and do not
depend on the resolution.
"""
from __future__ import annotations

import cv2
import numpy as np

from .flow import PairFlows


def scale_factor(width: int, work_width: int) -> int:
    """Integer reduction k = width // work_width (≥ 2), or 1 (full resolution) when ``work_width`` is 0 or the
    image is less than twice as wide."""
    if work_width <= 0 or width < 2 * work_width:
        return 1
    return width // work_width


def reduce_rgb(rgb: np.ndarray, k: int) -> np.ndarray:
    """(T, H, W, 3) uint8 → (T, H // k, W // k, 3) uint8, mean of each k×k block (OpenCV's area resampling)."""
    h, w = rgb.shape[1] // k, rgb.shape[2] // k
    return np.stack([cv2.resize(im[:h * k, :w * k], (w, h), interpolation=cv2.INTER_AREA) for im in rgb])


def reduce_depth(depth: np.ndarray, k: int) -> np.ndarray:
    """(T, H, W) metres → (T, H // k, W // k): every k-th pixel from (0, 0), unmixed."""
    h, w = depth.shape[1] // k, depth.shape[2] // k
    return np.ascontiguousarray(depth[:, :h * k:k, :w * k:k])


def reduce_K(K: np.ndarray, k: int) -> np.ndarray:
    """Intrinsics of the depth taken every k-th pixel: fx, fy, cx, cy divided by k."""
    out = np.asarray(K, np.float64).copy()
    out[:2] /= k
    return out


def expand_ids(ids: np.ndarray, k: int, H: int, W: int) -> np.ndarray:
    """(T, h, w) object ids → (T, H, W): each pixel repeated k×k; rows/columns past h·k, w·k copy the last."""
    big = np.repeat(np.repeat(ids, k, axis=1), k, axis=2)
    if big.shape[1] < H or big.shape[2] < W:
        big = np.pad(big, ((0, 0), (0, H - big.shape[1]), (0, W - big.shape[2])), mode="edge")
    return np.ascontiguousarray(big[:, :H, :W])


class ReducedFlows:
    """The pair flows of the small image from the full-resolution ones (``flows(t) -> (fwd, bwd)``, px of the
    small image): every k-th vector, divided by k. Time is counted by the full-resolution :class:`PairFlows`."""

    def __init__(self, full: PairFlows, k: int, h: int, w: int):
        self.full, self.k, self.h, self.w = full, k, h, w

    def __call__(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        k, h, w = self.k, self.h, self.w
        fwd, bwd = self.full.half(t)           # strided first: a 1/k² of the conversion to float32
        return (fwd[:h * k:k, :w * k:k].astype(np.float32) / k,
                bwd[:h * k:k, :w * k:k].astype(np.float32) / k)
