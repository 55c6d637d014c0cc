"""Optical-flow tracking of hand keypoints through detector misses (bikvil_handpose.flow and its use in core)."""
from __future__ import annotations

import pytest

pytest.importorskip("mediapipe")

import numpy as np  # noqa: E402

from bikvil_handpose.core import estimate_demo  # noqa: E402
from bikvil_handpose.detect import HandDetector, HandposeError  # noqa: E402
from bikvil_handpose.flow import track_misses  # noqa: E402
from bikvil_handpose.settings import HandposeSettings  # noqa: E402
from bikvil_shared.frames import assemble  # noqa: E402


def _sequence(T: int = 12, step=(3, 1), size=(240, 320)):
    """Grey frames of a textured 60-px square moving by ``step`` pixels per frame over a smooth background,
    and its 21 'keypoints' (a fixed pattern inside the square) per frame (T, 21, 2)."""
    rng = np.random.default_rng(0)
    H, W = size
    yy, xx = np.mgrid[0:H, 0:W]
    bg = (60 + 40 * np.sin(xx / 37.0) * np.cos(yy / 29.0)).astype(np.float64)
    patch = np.kron(rng.integers(80, 255, (15, 15)), np.ones((4, 4)))      # 60×60, 4-px texture cells
    kp0 = np.c_[rng.uniform(12, 48, 21), rng.uniform(12, 48, 21)]          # inside the patch
    frames, kps = [], []
    for t in range(T):
        x0, y0 = 40 + step[0] * t, 60 + step[1] * t
        im = bg.copy()
        im[y0:y0 + 60, x0:x0 + 60] = patch
        frames.append(np.clip(im, 0, 255).astype(np.uint8))
        kps.append(kp0 + [x0, y0])
    return frames, np.array(kps)


def test_keypoints_follow_a_moving_pattern_forward_and_backward():
    frames, kp = _sequence()
    s = HandposeSettings(flow_max_frames=20)
    fwd = track_misses(frames, {0: kp[0]}, s)
    assert sorted(fwd) == list(range(1, len(frames)))
    for t, (uv, src, k) in fwd.items():
        assert src == 0 and k == t
        assert np.abs(uv - kp[t]).max() < 0.5, f"frame {t}: off by {np.abs(uv - kp[t]).max():.2f} px"
    last = len(frames) - 1
    bwd = track_misses(frames, {last: kp[last]}, s)
    assert sorted(bwd) == list(range(last)) and all(src == last for _uv, src, _k in bwd.values())
    assert max(np.abs(uv - kp[t]).max() for t, (uv, _s, _k) in bwd.items()) < 0.5


def test_nearer_source_wins_and_the_frame_limit_holds():
    frames, kp = _sequence(T=12)
    both = track_misses(frames, {0: kp[0], 11: kp[11]}, HandposeSettings(flow_max_frames=20))
    assert {t: v[1] for t, v in both.items()} == {**{t: 0 for t in range(1, 6)}, **{t: 11 for t in range(6, 11)}}
    short = track_misses(frames, {0: kp[0]}, HandposeSettings(flow_max_frames=3))
    assert sorted(short) == [1, 2, 3]
    assert track_misses(frames, {0: kp[0]}, HandposeSettings(flow_max_frames=0)) == {}


def test_tracking_stops_where_the_pattern_vanishes():
    frames, kp = _sequence(T=10)
    frames[5] = np.full_like(frames[5], 100)   # the pattern is gone (a flat frame: no flow to follow)
    got = track_misses(frames, {0: kp[0]}, HandposeSettings(flow_max_frames=20))
    assert sorted(got) == [1, 2, 3, 4]


def test_bad_input_is_a_clear_error():
    frames, kp = _sequence(T=4)
    s = HandposeSettings()
    with pytest.raises(HandposeError, match="frame 0: keypoints must be finite"):
        track_misses(frames, {0: kp[0][:5]}, s, "demo d")
    with pytest.raises(HandposeError, match="keypoints given for frame 9 of 4"):
        track_misses(frames, {9: kp[0]}, s)
    with pytest.raises(HandposeError, match="frame 2: grey frames must be"):
        track_misses(frames[:2] + [frames[2].astype(np.float32)] + frames[3:], {0: kp[0]}, s)


class _Missing:
    """The real MediaPipe detector whose hands are hidden in some frames (a detector miss)."""

    def __init__(self, s: HandposeSettings, hide: set[int]):
        self.det, self.hide, self.t = HandDetector(s), hide, 0

    def detect(self, rgb, where="frame"):
        got = self.det.detect(rgb, where)
        self.t += 1
        return [] if self.t - 1 in self.hide else got

    def close(self):
        self.det.close()


def test_missed_frames_of_a_rendered_demo_are_tracked_close_to_the_truth(fixture_demo):
    fb, truth = fixture_demo
    f = assemble([fb])
    s = HandposeSettings(fill_gap_frames=0, fill_still_gap_frames=0)
    full = estimate_demo(f.rgb, f.depth, f.camera, s, hands=fb.hands, where="fixture")
    assert set(full.timings) == {"detect", "lift", "hand_flow"} and full.timings["detect"] > 0.0   # stage breakdown
    assert all(v >= 0.0 for v in full.timings.values())
    found = np.isfinite(full.hands["left_hand"]).all(axis=(1, 2)) & ~full.tracked["left_hand"]
    run = [t for t in range(2, len(found) - 4) if found[t - 1:t + 4].all()]
    assert run, "the fixture has no run of detected frames to hide"
    hide = set(range(run[0], run[0] + 4))
    det = _Missing(s, hide)
    try:
        res = estimate_demo(f.rgb, f.depth, f.camera, s, hands=fb.hands, where="fixture", detector=det)
    finally:
        det.close()
    J, tr, sc = res.hands["left_hand"], res.tracked["left_hand"], res.score["left_hand"]
    gt = truth["hands_cam/left_hand"]
    for t in sorted(hide):
        assert tr[t] and np.isfinite(J[t]).all(), f"frame {t} not tracked"
        assert 0 < sc[t] < full.score["left_hand"][t]
        err = float(np.median(np.linalg.norm(J[t] - gt[t], axis=1)))
        print(f"frame {t}: tracked, median joint error {err * 1000:.1f} mm")
        assert err < 0.03
    det = _Missing(s, hide)
    try:
        off = estimate_demo(f.rgb, f.depth, f.camera, HandposeSettings(fill_gap_frames=0, fill_still_gap_frames=0,
                                                                       flow_max_frames=0),
                            hands=fb.hands, detector=det)
    finally:
        det.close()
    assert not np.isfinite(off.hands["left_hand"][sorted(hide)]).any()   # without flow the misses stay


class _Scripted:
    """A detector that returns given detections per frame (frame index → list of Detection)."""

    def __init__(self, per_frame):
        self.per_frame, self.t = per_frame, 0

    def detect(self, rgb, where="frame"):
        self.t += 1
        return list(self.per_frame.get(self.t - 1, []))

    def close(self):
        pass


def test_a_hand_is_not_followed_by_flow_where_the_other_hand_is_seen_in_front_of_it():
    """With ``flow_yields_to_other_hand``: the right hand, detected in frames 0-1, would be followed by flow
    through the rest; the left hand is detected in frames 2.. on the very pixels the flow carries it to (it
    passed in front of the right one, as when the spoon is put on the plate the other hand holds): those frames
    are the left hand's, the right one is missing there, not lifted onto the left one. Without the left hand
    the flow keeps the right one; with the setting off (the default) too."""
    from bikvil_handpose.core import Intrinsics
    from bikvil_handpose.detect import Detection

    frames, kp = _sequence(T=8)
    rgb = [np.repeat(g[:, :, None], 3, axis=2) for g in frames]
    depth = [np.full(g.shape, 0.6, np.float32) for g in frames]
    cam = Intrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
    world = np.zeros((21, 3))
    s = HandposeSettings(flow_max_frames=20, fill_gap_frames=0, fill_still_gap_frames=0, side_prior="none",
                         flow_yields_to_other_hand=True)
    right = {t: [Detection(kp[t], world, "right_hand", 1.0)] for t in (0, 1)}
    alone = estimate_demo(rgb, depth, cam, s, detector=_Scripted(right))
    assert alone.tracked["right_hand"][2:].all() and np.isfinite(alone.hands["right_hand"]).all()
    both = {**right, **{t: [Detection(kp[t], world, "left_hand", 1.0)] for t in range(2, 8)}}
    res = estimate_demo(rgb, depth, cam, s, detector=_Scripted(both))
    assert np.isfinite(res.hands["left_hand"][2:]).all() and not res.tracked["left_hand"][2:].any()
    assert np.isfinite(res.hands["right_hand"][:2]).all() and not np.isfinite(res.hands["right_hand"][2:]).any()
    assert not res.tracked["right_hand"].any()
    s.flow_yields_to_other_hand = False                  # the default: the flow keeps it (onto the left hand)
    off = estimate_demo(rgb, depth, cam, s, detector=_Scripted(both))
    assert off.tracked["right_hand"][2:].all()
