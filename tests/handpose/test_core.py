"""Pure parts of handpose: lifting with occlusion, handedness over time, frame decoding, pass-through."""
from __future__ import annotations

import pytest

pytest.importorskip("mediapipe")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bikvil_proto.perception import CameraInfo, FrameBatch  # noqa: E402
from bikvil_handpose.assign import consistent_hands, drop_duplicates  # noqa: E402
from bikvil_handpose.core import Intrinsics, check_frame, pass_through  # noqa: E402
from bikvil_handpose.detect import Detection, HandposeError, corrected_label  # noqa: E402
from bikvil_proto import DecodeError, decode, encode  # noqa: E402
from bikvil_shared.frames import FrameAssembler, FrameError  # noqa: E402
from bikvil_handpose.lift import lift_hand  # noqa: E402
from bikvil_handpose.settings import HandposeSettings  # noqa: E402

CAM = Intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)


def _hand(centre=(0.0, 0.0, 0.6), seed=0) -> np.ndarray:
    """21 joints on a 5×5 grid 3 cm apart (so their skin patches do not overlap), ±2 cm in depth."""
    rng = np.random.default_rng(seed)
    g = np.array([(i % 5 - 2, i // 5 - 2) for i in range(21)], float) * 0.03
    return np.asarray(centre) + np.column_stack([g, rng.uniform(-0.02, 0.02, 21)])


def _scene(J: np.ndarray, offset: float, occluders=(), table=0.9):
    """Depth image: a table, a 9×9 px skin patch per joint at (joint depth − offset), objects in front of
    ``occluders`` joints (depth 0.3 m, mask id 1)."""
    depth = np.full((CAM.height, CAM.width), table, np.float32)
    mask = np.zeros(depth.shape, np.uint8)
    uv = np.stack([J[:, 0] / J[:, 2] * CAM.fx + CAM.cx, J[:, 1] / J[:, 2] * CAM.fy + CAM.cy], 1)
    for (u, v), z in sorted(zip(uv, J[:, 2]), key=lambda p: -p[1]):  # far first, near ones on top
        c, r = int(round(u)), int(round(v))
        depth[r - 4:r + 5, c - 4:c + 5] = z - offset
    for j in occluders:
        c, r = int(round(uv[j, 0])), int(round(uv[j, 1]))
        depth[r - 3:r + 4, c - 3:c + 4] = 0.3
        mask[r - 3:r + 4, c - 3:c + 4] = 1
    return uv, depth, mask


def test_lift_recovers_joints_from_depth():
    s = HandposeSettings()
    J = _hand()
    uv, depth, _ = _scene(J, s.joint_depth_offset_m)
    X, vis = lift_hand(uv, J - J.mean(0), depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy, s)
    assert vis.all()
    assert np.abs(X - J).max() < 1e-4


@pytest.mark.parametrize("use_mask", [True, False])
def test_lift_rebases_occluded_joints_on_a_visible_one(use_mask):
    s = HandposeSettings()
    J = _hand(seed=1)
    occluded = [0, 8, 12, 16]  # the wrist (first anchor choice) and three fingertips
    uv, depth, mask = _scene(J, s.joint_depth_offset_m, occluded)
    world = J - J.mean(0) + np.random.default_rng(2).normal(0, 0.002, (21, 3))  # MediaPipe-like, noisy
    X, vis = lift_hand(uv, world, depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy, s, mask if use_mask else None)
    assert not vis[occluded].any() and vis.sum() == 21 - len(occluded)
    err = np.linalg.norm(X - J, axis=1)
    assert err[occluded].max() < 0.008          # placed by the relative depth, not at the occluder (0.3 m)
    assert err[vis].max() < 1e-4


def test_chain_check_drops_a_reading_off_the_hand_and_depth_sign_is_fitted():
    s = HandposeSettings(fit_depth_sign=True)
    J = _hand(seed=3)
    uv, depth, _ = _scene(J, s.joint_depth_offset_m)
    c, r = int(round(uv[8, 0])), int(round(uv[8, 1]))
    depth[r - 4:r + 5, c - 4:c + 5] = J[8, 2] - 0.12  # something unmasked 12 cm in front of the index tip
    mirrored = J - J.mean(0)
    mirrored[:, 2] *= -1  # MediaPipe's depth ambiguity: the mirror image of the hand
    X, vis = lift_hand(uv, mirrored, depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy, s)
    assert not vis[8] and vis.sum() == 20
    assert np.linalg.norm(X[8] - J[8]) < 1e-3  # re-based on its parent (7) with the fitted sign


def test_a_forearm_in_front_of_the_wrist_does_not_drop_the_knuckles():
    """The wrist's pixel sees the forearm 14.5 cm nearer (not masked: arms are not objects). The chain check walks
    from the wrist; without checking the wrist against the knuckles first it would drop the whole palm."""
    s = HandposeSettings()
    J = _hand(seed=4)
    J[0] = [J[9, 0] + 0.045, J[9, 1], np.median(J[[5, 9, 13, 17], 2])]   # beside the middle knuckle, off the grid
    uv, depth, _ = _scene(J, s.joint_depth_offset_m)
    c, r = int(round(uv[0, 0])), int(round(uv[0, 1]))
    depth[r - 4:r + 5, c - 4:c + 5] = J[0, 2] - 0.145     # farther than any wrist-knuckle bone + tolerance
    X, vis = lift_hand(uv, J - J.mean(0), depth, CAM.fx, CAM.fy, CAM.cx, CAM.cy, s)
    assert not vis[0] and vis[[5, 9, 13, 17]].all()
    assert np.linalg.norm(X[9] - J[9]) < 1e-4 and np.linalg.norm(X[0] - J[0]) < 1e-3


def test_lift_without_depth_gives_nan():
    s = HandposeSettings()
    J = _hand()
    uv = np.stack([J[:, 0] / J[:, 2] * CAM.fx + CAM.cx, J[:, 1] / J[:, 2] * CAM.fy + CAM.cy], 1)
    X, vis = lift_hand(uv, J - J.mean(0), np.full((240, 320), np.nan, np.float32), CAM.fx, CAM.fy, CAM.cx,
                       CAM.cy, s)
    assert np.isnan(X).all() and not vis.any()


def test_mirror_correction():
    assert corrected_label("Left", mirrored_input=False) == "right_hand"
    assert corrected_label("Right", mirrored_input=False) == "left_hand"
    assert corrected_label("Left", mirrored_input=True) == "left_hand"


def _det(u, v, label, score=0.9, size=40.0):
    uv = np.array([u, v]) + np.random.default_rng(int(u * 7 + v)).uniform(-size / 2, size / 2, (21, 2))
    return Detection(uv=uv, world=np.zeros((21, 3)), label=label, score=score)


def test_handedness_consistent_over_time_despite_flicker():
    frames = []
    for t in range(20):
        # left hand on the image's left drifting right, right hand on the right; labels flicker 1 in 4
        flick = t % 4 == 0
        frames.append([_det(80 + 2 * t, 120, "right_hand" if flick else "left_hand"),
                       _det(240 - 2 * t, 120, "left_hand" if flick else "right_hand")])
    frames[7] = frames[7][:1]  # the right hand missed for a frame
    out = consistent_hands(frames, 320, 240, gate=0.25, max_gap=5)
    assert sorted(out["left_hand"]) == list(range(20))
    assert sorted(out["right_hand"]) == [t for t in range(20) if t != 7]
    assert all(d.centre[0] < 160 for d in out["left_hand"].values())
    assert all(d.centre[0] > 160 for d in out["right_hand"].values())


def test_a_track_that_lost_its_hand_does_not_take_the_other_one():
    """The left hand (on the image's left) is seen in frames 0-9 at u = 140, then missed; the right hand appears
    at u = 200 from frame 12, well inside the position gate. It must start its own right-hand track, and a
    spurious second reading of the left hand for one frame must not flip that track's label."""
    frames = [[_det(140, 120, "left_hand")] for _ in range(10)] + [[], []]
    frames += [[_det(200, 120, "right_hand")] for _ in range(8)]
    frames[5] = frames[5] + [_det(150, 95, "right_hand", score=0.5)]   # a distorted duplicate
    out = consistent_hands(frames, 320, 240, 0.25, 5, min_track_frames=2, label_penalty=1.0)
    assert sorted(out["left_hand"]) == list(range(10))
    assert sorted(out["right_hand"]) == list(range(12, 20))
    by_position = consistent_hands(frames, 320, 240, 0.25, 5, min_track_frames=2)   # the old behaviour
    assert len(by_position["left_hand"]) == 18


def test_side_prior_overrides_a_consistently_wrong_detector_and_duplicates_merge():
    frames = [[_det(60, 100, "right_hand", score=0.6)] for _ in range(6)]  # a left hand called right
    out = consistent_hands(frames, 320, 240, 0.25, 5, side_prior="egocentric", side_weight=1.0)
    assert len(out["left_hand"]) == 6 and not out["right_hand"]
    out = consistent_hands(frames, 320, 240, 0.25, 5, side_prior="none")
    assert len(out["right_hand"]) == 6
    a = _det(100, 100, "left_hand", 0.9)
    b = Detection(uv=a.uv + 1.5, world=a.world, label="right_hand", score=0.5)
    assert drop_duplicates([b, a], 0.3) == [a]
    with pytest.raises(ValueError, match="side_prior"):
        consistent_hands(frames, 320, 240, 0.25, 5, side_prior="sideways")


def _png(img):
    return cv2.imencode(".png", img)[1].tobytes()


def _batch(n=2, first=0, total=2, **kw):
    cam = CameraInfo(width=32, height=24, fx=30, fy=30, cx=15.5, cy=11.5)
    args = dict(task="t", demo="d", first=first, total=total, fps=10.0, camera=cam, objects=["cup"],
                rgb=[_png(np.zeros((24, 32, 3), np.uint8))] * n, depth=[_png(np.full((24, 32), 600, np.uint16))] * n)
    args.update(kw)
    return FrameBatch(**args)


def test_frame_batches_checked_and_decoded():
    """Handpose's frames come from the shared assembler (numpy 1.26 here); bad counts are refused when decoded."""
    asm = FrameAssembler()
    assert not asm.add(_batch(n=1, total=3)).complete
    f = asm.add(_batch(n=2, first=1, total=3)).decode()
    assert f.rgb[0].shape == (24, 32, 3) and abs(float(f.depth[2][0, 0]) - 0.6) < 1e-6 and f.masks is None
    with pytest.raises(ValueError, match="2 rgb images but 1 depth"):      # checked when built or decoded
        _batch(depth=[_png(np.zeros((24, 32), np.uint16))])
    with pytest.raises(ValueError, match="beyond total"):
        _batch(first=1, total=2)
    with pytest.raises(DecodeError, match="width"):
        decode(encode(_batch(camera=CameraInfo(width=0, height=24, fx=30, fy=30, cx=1, cy=1))), FrameBatch)
    with pytest.raises(FrameError, match="frame 0: rgb is not a decodable"):
        asm.add(_batch(demo="b1", rgb=[b"\x89PNG nope", _png(np.zeros((24, 32, 3), np.uint8))])).decode()
    with pytest.raises(FrameError, match="frame 0: depth must be a 16-bit"):
        asm.add(_batch(demo="b2", depth=[_png(np.zeros((24, 32, 3), np.uint8))] * 2)).decode()


def test_bad_frames_named():
    with pytest.raises(HandposeError, match="frame 3: rgb is 10x10"):
        check_frame(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10)), None, CAM, "demo x frame 3")
    with pytest.raises(HandposeError, match="rgb must be"):
        check_frame(np.zeros((240, 320), np.uint8), np.zeros((240, 320)), None, CAM, "f")
    with pytest.raises(HandposeError, match="depth must be"):
        check_frame(np.zeros((240, 320, 3), np.uint8), np.zeros((10, 320)), None, CAM, "f")


def test_pass_through_of_bundle_keypoints():
    kp = np.random.default_rng(0).normal(0, 0.1, (10, 21, 3)).astype(np.float32)
    kp[3] = np.nan
    r = pass_through({"right_hand": kp}, [0, 3, 6, 9])
    assert r.hands["right_hand"].shape == (4, 21, 3)
    np.testing.assert_array_equal(r.hands["right_hand"][2], kp[6])
    assert r.score["right_hand"].tolist() == [1.0, 0.0, 1.0, 1.0]
    with pytest.raises(HandposeError, match="unknown hand"):
        pass_through({"third_hand": kp}, [0])
    with pytest.raises(HandposeError, match="frame 12"):
        pass_through({"left_hand": kp}, [12])
