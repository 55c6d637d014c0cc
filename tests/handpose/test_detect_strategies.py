"""Detection strategies for held hands: short-gap filling, mirrored-crop parsing, downscaled detection."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("mediapipe")

import numpy as np  # noqa: E402

from bikvil_handpose.core import fill_gaps  # noqa: E402
from bikvil_handpose.detect import HandDetector, HandposeError, skin_blobs  # noqa: E402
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


def test_long_gaps_are_filled_only_while_the_hand_is_still():
    T = 30
    J = np.full((T, 21, 3), np.nan)
    J[0], J[25] = 0.0, 0.01          # held in place: 1 cm across a 24-frame gap
    fill_gaps(J, 30, still_m=0.03)
    assert np.isfinite(J[:26]).all() and np.allclose(J[12], 0.01 * 12 / 25)
    K = np.full((T, 21, 3), np.nan)
    K[0], K[25] = 0.0, 0.2           # moved 35 cm: not filled
    assert not np.isfinite(fill_gaps(K, 30, still_m=0.03)[1:25]).any()


def test_a_hand_found_twice_mirrored_is_one_hand():
    """A crop and its mirror image can return the same hand with the fingers mirrored: same place, one hand."""
    from bikvil_handpose.assign import drop_duplicates
    from bikvil_handpose.detect import Detection

    uv = np.c_[np.linspace(100, 140, 21), np.linspace(80, 110, 21)]
    mirrored = np.c_[uv[::-1, 0], uv[:, 1]]       # landmarks far apart, centre the same
    a = Detection(uv=uv, world=np.zeros((21, 3)), label="left_hand", score=0.9)
    b = Detection(uv=mirrored, world=np.zeros((21, 3)), label="left_hand", score=0.7)
    other = Detection(uv=uv + [120, 0], world=np.zeros((21, 3)), label="right_hand", score=0.8)
    kept = drop_duplicates([b, a, other], 0.3)
    assert kept == [a, other]


def test_skin_blobs_find_an_arm_not_a_pink_plate_or_a_golden_spoon():
    import cv2

    img = np.full((240, 320, 3), 128, np.uint8)
    cv2.circle(img, (160, 100), 35, (220, 170, 185), -1)          # pink plate
    cv2.line(img, (40, 200), (120, 190), (210, 175, 60), 4)         # golden spoon
    cv2.line(img, (300, 110), (200, 115), (189, 145, 117), 18)      # forearm + hand, skin tone
    blobs = skin_blobs(img, HandposeSettings())
    assert len(blobs) == 1
    (x, y, w, h), crops = blobs[0]
    assert 185 <= x <= 195 and 290 <= x + w <= 312
    ends = sorted(c[0][0] for c in crops[1:])
    assert ends[0] < 230 and ends[1] > 270      # one crop at each end of the arm


def test_skin_proposals_find_the_hand_holding_a_plate(data_dir):
    """A rendered frame (320×240) where the full-frame detector sees only the left hand: the right hand, side-on
    on the plate's rim, is found in a crop around its skin blob."""
    import json

    import cv2

    rgb = cv2.cvtColor(cv2.imread(str(data_dir / "held_plate_hand.png")), cv2.COLOR_BGR2RGB)
    truth = json.loads((data_dir / "held_plate_hand.json").read_text())["joint_centre_uv"]
    plain = HandposeSettings(roi_redetect=False, skin_proposals=False)
    with HandDetector(plain) as det:
        assert len(det.detect(rgb)) == 1
    with HandDetector(HandposeSettings(roi_redetect=False)) as det:
        found = det.detect(rgb)
    assert len(found) == 2
    far = max(found, key=lambda d: d.centre[0])
    assert np.linalg.norm(far.centre - truth["right_hand"]) < 15
