"""Hand and arm pixels from RGB-D alone, removed from object masks before any clustering.

Skin: a pixel is skin when its colour lies in the skin box of HSV (hue ``skin_hue_min_deg``..``skin_hue_max_deg``,
saturation ``skin_sat_min``..``skin_sat_max``, value ≥ ``skin_val_min``). Lambert shading and a multiplicative texture scale R, G and B alike, so
hue and saturation of a surface stay put under the light; value only drops in shadow. The skin mask is grown
by ``skin_dilate_px`` (scaled with the image width, see :func:`scaled_px`) to take the fingers' shaded edges.

Arm: a depth cluster that holds an object and the demonstrator's arm (the hand touches the object, the arm runs
to the image border) is cut at the hand: the skin pixels are taken out before clustering
(:class:`.masks.DepthSegmenter`), the arm (sleeve or forearm) then falls apart from the object, touches the
image border and is skipped; after frame 0 the arm is never a candidate (:mod:`.propagate`).
"""
from __future__ import annotations

import cv2
import numpy as np

from .morph import dilate_disc
from .settings import MaskSettings


def scaled_px(px: int, width: int) -> int:
    """A pixel radius given for a 320 px wide image, scaled to ``width`` (at least 1 when ``px`` > 0)."""
    return 0 if px <= 0 else max(1, int(round(px * width / 320.0)))


def scaled_area_px(px: int, width: int) -> int:
    """A pixel count given for a 320 px wide image, scaled by area to ``width`` (at least 1 when ``px`` > 0)."""
    return 0 if px <= 0 else max(1, int(round(px * (width / 320.0) ** 2)))


def skin_mask(rgb: np.ndarray, s: MaskSettings, grow: bool = True) -> np.ndarray:
    """(H, W) bool: skin-coloured pixels of ``rgb`` (H, W, 3) uint8 RGB, grown by ``skin_dilate_px`` (with
    ``grow``; without, the skin's own pixels: their depth is the hand's)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(np.float32)     # H in 0..255 for 0..360°
    h = hsv[..., 0] * (360.0 / 256.0)
    sat, val = hsv[..., 1] / 255.0, hsv[..., 2] / 255.0
    skin = ((h >= s.skin_hue_min_deg) & (h <= s.skin_hue_max_deg) & (sat >= s.skin_sat_min)
            & (sat <= s.skin_sat_max) & (val >= s.skin_val_min))
    skin = cv2.morphologyEx(skin.astype(np.uint8), cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))  # lone pixels
    r = scaled_px(s.skin_dilate_px, rgb.shape[1]) if grow else 0
    if r > 0:
        skin = dilate_disc(skin, r)
    return skin.astype(bool)


def touches_border(mask: np.ndarray) -> bool:
    """The mask reaches the image border."""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
