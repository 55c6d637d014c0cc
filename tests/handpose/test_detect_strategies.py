"""Detection strategies for held hands: short-gap filling, mirrored-crop parsing, downscaled detection."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("mediapipe")

import numpy as np  # noqa: E402

from bikvil_handpose.core import fill_gaps  # noqa: E402
from bikvil_handpose.detect import HandDetector, HandposeError  # noqa: E402
from bikvil_handpose.settings import HandposeSettings  # noqa: E402


def test_short_gaps_are_interpolated_long_ones_and_ends_are_not():
    T = 14
    J = np.full((T, 21, 3), np.nan)
    for t in (0, 3, 4, 12):
        J[t] = t  # every coordinate = frame index: interpolation reproduces it exactly
    fill_gaps(J, 2)
    ok = np.isfinite(J).all(axis=(1, 2))
    assert ok.tolist() == [True, True, True, True, True] + [False] * 7 + [True, False]
    assert np.allclose(J[1], 1.0) and np.allclose(J[2], 2.0)
    K = np.full((4, 21, 3), np.nan)
    K[0], K[3] = 0.0, 3.0
    assert not np.isfinite(fill_gaps(K.copy(), 0)[1:3]).any()   # 0 turns filling off
    assert np.allclose(fill_gaps(K, 2)[1:3, 0, 0], [1.0, 2.0])


def _result(xs, ys, label="Left", wx=None):
    lm = [SimpleNamespace(x=x, y=y, z=0.0) for x, y in zip(xs, ys)]
    wl = [SimpleNamespace(x=v, y=0.0, z=0.0) for v in (wx if wx is not None else np.zeros(21))]
    return SimpleNamespace(multi_hand_landmarks=[SimpleNamespace(landmark=lm)],
                           multi_hand_world_landmarks=[SimpleNamespace(landmark=wl)],
                           multi_handedness=[SimpleNamespace(classification=[SimpleNamespace(label=label,
                                                                                            score=0.8)])])


def test_mirrored_crop_maps_back_to_the_frame_and_swaps_the_label():
    det = HandDetector.__new__(HandDetector)   # _parse only needs the settings
    det.settings = HandposeSettings()
    xs, ys = np.linspace(0.1, 0.4, 21), np.linspace(0.2, 0.6, 21)
    wx = np.linspace(-0.05, 0.05, 21)
    # a crop of 200×100 px taken at (50, 30) of the frame and enlarged 2× (so 100×50 frame pixels)
    plain, = det._parse(_result(xs, ys, "Left", wx), 200, 100, 50, 30, 2.0)
    mirr, = det._parse(_result(1.0 - xs, ys, "Right", -wx), 200, 100, 50, 30, 2.0, flipped=True)
    assert np.allclose(plain.uv, mirr.uv) and np.allclose(plain.world, mirr.world)
    assert plain.label == mirr.label == "right_hand"   # MediaPipe's "Left" on a non-mirrored camera
    assert np.allclose(plain.uv[0], [50 + 0.1 * 200 / 2 - 0.5, 30 + 0.2 * 100 / 2 - 0.5])


def test_downscaled_detection_runs_and_new_settings_come_from_the_environment():
    """A frame larger than detect_max_side_px is shrunk for MediaPipe (that its landmarks come back in full-frame
    pixels is shown on the rendered fixture in test_mediapipe: 3-D error within 15 mm at 640×480)."""
    import cv2

    rng = np.random.default_rng(0)
    big = np.full((480, 640, 3), 120, np.uint8)
    cv2.circle(big, (320, 240), 60, (220, 170, 140), -1)
    big = np.clip(big.astype(int) + rng.integers(-5, 6, big.shape), 0, 255).astype(np.uint8)
    with HandDetector(HandposeSettings(detect_max_side_px=320)) as d:
        got = d.detect(big)   # a disc is no hand: nothing found, but the downscaled path ran
        assert isinstance(got, list)
        with pytest.raises(HandposeError, match="uint8"):
            d.detect(big.astype(np.float32))
    s = HandposeSettings.from_env({"BIKVIL_HANDPOSE_DETECT_MAX_SIDE_PX": "0", "BIKVIL_HANDPOSE_FILL_GAP_FRAMES": "0",
                                   "BIKVIL_HANDPOSE_ROI_FLIP": "false"})
    assert (s.detect_max_side_px, s.fill_gap_frames, s.roi_flip) == (0, 0, False)
