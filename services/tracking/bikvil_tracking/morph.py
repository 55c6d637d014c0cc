"""Dilation by a disc, computed only around the pixels that are set (pure).

``cv2.dilate`` with a (2r+1)² ellipse costs the same for a few set pixels as for many; at 640x480 with the radii
the mask propagation uses (tens of pixels) that was 10 ms a call. Every pixel the dilation sets lies within r of
a set pixel, so dilating the set pixels' bounding box grown by r (clipped to the image) gives the same mask.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


@lru_cache(maxsize=64)
def disc(r: int) -> np.ndarray:
    """OpenCV's (2r+1)² elliptic structuring element."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)


def dilate_disc(mask: np.ndarray, r: int) -> np.ndarray:
    """``cv2.dilate(mask, disc(r))`` as uint8 (H, W), equal pixel for pixel, working only on the set pixels'
    box grown by ``r``."""
    m = np.asarray(mask).astype(np.uint8, copy=False)
    out = np.zeros_like(m)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if r <= 0 or not len(rows):
        return m.copy() if r <= 0 else out
    y0, y1 = max(rows[0] - r, 0), min(rows[-1] + r + 1, m.shape[0])
    x0, x1 = max(cols[0] - r, 0), min(cols[-1] + r + 1, m.shape[1])
    out[y0:y1, x0:x1] = cv2.dilate(np.ascontiguousarray(m[y0:y1, x0:x1]), disc(r))
    return out
