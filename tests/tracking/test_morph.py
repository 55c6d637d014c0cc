"""Disc dilation around the set pixels equals OpenCV's full-image dilation."""
import cv2
import numpy as np

from bikvil_tracking.flow import to_half
from bikvil_tracking.morph import dilate_disc, disc


def test_dilate_disc_equals_cv2_dilate_everywhere():
    rng = np.random.default_rng(3)
    for r in (0, 1, 4, 17, 40):
        for case in range(6):
            m = np.zeros((120, 160), np.uint8)
            if case == 1:
                m[0, 0] = 1                                   # at a corner: the box is clipped
            elif case == 2:
                m[119, 80] = m[60, 159] = 1                   # two edges
            elif case >= 3:
                m[rng.integers(0, 120, 5 * case), rng.integers(0, 160, 5 * case)] = 1
            want = cv2.dilate(m, disc(r)) if r > 0 else m
            assert np.array_equal(dilate_disc(m.astype(bool), r), want), (r, case)


def test_to_half_is_numpys_float16_bit_for_bit():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(size=20000).astype(np.float32) * s for s in (1e-8, 1e-6, 3e-5, 6e-5, 1e-3, 1, 900)]
                       + [np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 2**-14, -2**-14, 2**-25, 3 * 2**-26, 2**-24],
                                   np.float32)])
    assert np.array_equal(to_half(x).view(np.uint16), x.astype(np.float16).view(np.uint16))
    flow = rng.normal(size=(48, 64, 2)).astype(np.float32) * 1e-5
    assert to_half(flow).shape == flow.shape and to_half(flow).dtype == np.float16
