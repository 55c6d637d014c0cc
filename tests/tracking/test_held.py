"""Held-object prior (bikvil_tracking.held): a held object moves with its hand's keypoints, an object no hand holds
stays put unless a motion beats that by a margin (toy tabletop of scene.py with a skin-coloured box hand)."""
import dataclasses

import numpy as np
import pytest

from bikvil_tracking.flow import DISFlow, PairFlows
from bikvil_tracking.held import (IDENTITY, Contact, contact, cover_fraction, grip_bound, joint_distance,
                                 needed_gain, palm_motion, pick, put_down, slips)
from bikvil_tracking.propagate import MaskPropagator, propagate_demo
from bikvil_tracking.settings import MaskSettings, TrackingSettings

from .hand_scene import grasp_demo, skin_texture
from .scene import Box, box_points, camera, render, texture

IDENT = (np.eye(3), np.zeros(3))


def hand_joints(path: np.ndarray, top_z: float, seed: int = 0, noise_m: float = 0.001) -> np.ndarray:
    """(T, 21, 3) keypoints of a box hand lying flat (its top at depth ``top_z``) whose centre follows ``path``
    (T, 3: x, y, yaw): wrist towards +x, finger roots across it, fingertips towards -x; ±``noise_m`` noise."""
    local = np.zeros((21, 2))
    local[0] = [0.04, 0.0]                               # a palm about 7 cm long and 6 cm wide
    for f in range(5):                                   # thumb, index, middle, ring, pinky: root .. tip
        y = -0.03 + 0.015 * f
        for k in range(4):
            local[1 + 4 * f + k] = [-0.01 - 0.01 * k, y]
    rng = np.random.default_rng(seed)
    J = np.zeros((len(path), 21, 3))
    for t, (cx, cy, yaw) in enumerate(path):
        c, s = np.cos(yaw), np.sin(yaw)
        J[t, :, 0] = cx + c * local[:, 0] - s * local[:, 1]
        J[t, :, 1] = cy + s * local[:, 0] + c * local[:, 1]
        J[t, :, 2] = top_z
    return J + rng.normal(0, noise_m, J.shape)


def covered_grasp(T: int = 20, W: int = 320, H: int = 240, obj_height: float = 0.04, hand_height: float = 0.052,
                  onto: tuple = ((0, 5, 13, 19), (0.11, 0.0, 0.0, 0.2)), turn: float = 0.3):
    """A hand larger than the object comes from the right (0-4), covers all of it (5-12; carried 5 cm left,
    2 cm down the image and turned ``turn`` rad in 7-12) and leaves to the right (13-19): while carried nothing
    of the object is seen. ``onto``: the hand's offset from the object (m) at these frames. Returns (DemoFrames,
    hand keypoints (T, 21, 3), object Box)."""
    obj_path, hand_path = np.zeros((T, 3)), np.zeros((T, 3))
    for t in range(T):
        a = np.clip((t - 7) / 5.0, 0, 1)
        obj_path[t] = [-0.02 - 0.05 * a, 0.02 * a, turn * a]
        off = np.interp(t, *onto)                                          # 2.2 cm a frame onto it
        hand_path[t] = [obj_path[t, 0] + off, obj_path[t, 1], obj_path[t, 2]]
    obj = Box("cup", (0.06, 0.04), obj_height, obj_path, texture(1, 32, 1.0))
    other = Box("plate", (0.07, 0.07), 0.02, np.tile([0.08, -0.08, 0.0], (T, 1)), texture(2, 32, 1.0))
    hand = Box("hand", (0.09, 0.07), hand_height, hand_path, skin_texture(3))
    cam = camera(W, H, f=W * 150.0 / 160)
    rgb, depth, _ = render([obj, other, hand], cam, T)
    from bikvil_tracking.frames import DemoFrames
    f = DemoFrames(task="t", demo="d0", fps=15.0, camera=cam, objects=["cup", "plate"],
                   categories={"cup": "cup", "plate": "plate"}, rgb=rgb, depth=depth, masks=None)
    return f, {"right_hand": hand_joints(hand_path, 0.6 - hand_height)}, obj


def pose_error(obj: Box, pose, t: int) -> float:
    """Largest error (m) of the object's frame-0 top corners carried by ``pose`` against where they are at t."""
    truth = box_points(obj, np.array([[-0.03, -0.02], [0.03, 0.02], [0.03, -0.02], [0.0, 0.0]]))
    R, tr = pose
    return float(np.linalg.norm(truth[0] @ R.T + tr - truth[t], axis=1).max())


def test_a_hand_takes_an_object_keeps_it_until_the_release_distance_and_then_leaves_it_untouched():
    s = MaskSettings()
    pts = np.stack(np.meshgrid(np.linspace(0, 0.05, 6), np.linspace(0, 0.03, 4), [0.5]), -1).reshape(-1, 3)
    J = np.zeros((21, 3)) + [0.025, 0.015, 0.5]
    far = {"left_hand": J - [0, 0, s.held_release_m + 0.01]}
    mid = {"left_hand": J - [0, 0, (s.held_contact_m + s.held_release_m) / 2]}
    near = {"left_hand": J - [0, 0, s.held_contact_m / 2]}
    assert contact(None, pts, near, True, s.held_cover_fraction, s).holder == "left_hand"
    assert contact(None, pts, near, True, s.held_cover_fraction / 2, s).holder is None    # not hidden: passing by
    assert contact(None, pts, mid, True, 1.0, s).holder is None                            # not close enough to take
    assert contact("left_hand", pts, mid, True, 0.0, s).holder == "left_hand"             # ... but to keep
    c = contact("left_hand", pts, far, False, 0.0, s)
    assert c.holder is None and c.untouched and c.distance > s.held_release_m
    assert contact(None, pts, mid, True, 1.0, s).untouched              # every hand seen, none holds it: free
    lost = {"left_hand": np.full((21, 3), np.nan), "right_hand": far["left_hand"]}
    assert not contact(None, pts, lost, True, 0.0, s).untouched         # a hand not found and skin next to it
    assert contact(None, pts, lost, True, 0.5, s).holder == "skin"      # no keypoints near: the skin holds it
    assert contact(None, pts, lost, False, 0.0, s).untouched            # nothing near it at all


def test_a_held_object_whose_holder_is_lost_stays_held_by_the_skin_next_to_it_hidden_or_not():
    """The holder's keypoints vanish mid-transport: while skin touches the object it stays held by the skin (whose
    motion carries it) however little of its silhouette is hidden; once no skin touches it, it is free of that
    grip; with ``held_keep_lost`` off it needs the cover of a new take."""
    s = MaskSettings()
    pts = np.stack(np.meshgrid(np.linspace(0, 0.05, 6), np.linspace(0, 0.03, 4), [0.5]), -1).reshape(-1, 3)
    other = np.zeros((21, 3)) + [0.025, 0.015, 0.5 - 0.12]
    lost = {"left_hand": np.full((21, 3), np.nan), "right_hand": other}
    assert contact("left_hand", pts, lost, True, 0.0, s).holder == "skin"
    assert contact("skin", pts, lost, True, 0.0, s).holder == "skin"             # and the frames after
    assert contact("skin", pts, lost, False, 0.0, s).holder is None               # no skin next to it: let go
    assert contact(None, pts, lost, True, 0.0, s).holder is None                  # not held: a take needs cover
    off = dataclasses.replace(s, held_keep_lost=False)
    assert contact("left_hand", pts, lost, True, 0.0, off).holder is None


def test_the_prior_wins_unless_another_motion_beats_it_by_the_margin_and_the_palm_moves_rigidly():
    move = (np.eye(3), np.array([0.01, 0.0, 0.0]))
    assert pick([(100, move), (95, IDENT)], prior=1, margin=10) is IDENT
    assert pick([(120, move), (95, IDENT)], prior=1, margin=10) is move
    assert pick([(100, move), (95, IDENT)], prior=None, margin=10) is move
    assert pick([(100, move), (100, IDENTITY)], prior=None, margin=10) is IDENTITY   # equal scores: no motion
    assert pick([(100, IDENTITY), (100, move)], prior=None, margin=10) is IDENTITY
    J = hand_joints(np.array([[0.0, 0.0, 0.0], [0.03, -0.01, 0.4]]), 0.5, noise_m=0.0)
    R, t = palm_motion(J[0], J[1])
    assert np.allclose(J[0] @ R.T + t, J[1], atol=1e-9)                    # a flat rigid hand: every joint follows
    assert palm_motion(J[0], np.full((21, 3), np.nan)) is None


@pytest.fixture(scope="module")
def covered():
    return covered_grasp()


def test_a_held_object_cannot_be_pulled_out_of_the_hand_by_a_jump_but_a_keypoint_glitch_bounds_nothing():
    rng = np.random.default_rng(1)
    cur = rng.uniform(-0.05, 0.05, (200, 3)) + [0.0, 0.0, 0.6]
    palm = (np.eye(3), np.array([0.02, 0.0, 0.0]))          # the holding palm moved 2 cm this frame
    hands = {"left_hand": np.zeros((5, 21, 3))}
    at = grip_bound(cur, palm, "left_hand", hands, max_step_m=0.1)
    assert at is not None and np.allclose(at, cur + [0.02, 0.0, 0.0])
    s = MaskSettings()
    assert not slips(cur + [0.03, 0.0, 0.0], at, s.held_max_slip_m)          # 1 cm off the palm: a grip's play
    assert slips(cur + [0.09, 0.0, 0.0], at, s.held_max_slip_m)              # a 7 cm flow jump: refused
    assert not slips(cur + [0.09, 0.0, 0.0], None, s.held_max_slip_m)        # no bound, nothing refused
    assert grip_bound(cur, palm, "skin", hands, 0.1) is None                 # the skin alone bounds nothing
    assert grip_bound(cur, None, "left_hand", hands, 0.1) is None
    glitch = (np.eye(3), np.array([0.3, 0.0, 0.0]))                          # 30 cm in a frame: a bad detection
    assert grip_bound(cur, glitch, "left_hand", hands, max_step_m=0.1) is None


def test_an_object_carried_onto_a_support_is_put_down_when_the_palm_rises_but_not_at_its_pick_up():
    s = MaskSettings()
    plane = (np.array([0.0, 0.0, 1.0]), 0.0)                 # table z = 0, up = +z
    rng = np.random.default_rng(2)
    spoon = rng.uniform([-0.08, -0.01, 0.0], [0.08, 0.01, 0.01], (300, 3))   # lying on the table
    palm = hand_joints(np.array([[0.0, 0.0, 0.05]]), 0.5, noise_m=0.0)[0]
    up = palm + [0.0, 0.0, 0.01]                                             # 1 cm in a frame: 0.15 m/s at 15 fps
    assert put_down(spoon, [], plane, palm, up, 15.0, travelled_m=0.2, s=s)
    assert not put_down(spoon, [], plane, palm, up, 15.0, travelled_m=0.01, s=s)     # a pick-up: not carried yet
    assert not put_down(spoon, [], plane, palm, palm - [0.0, 0.0, 0.01], 15.0, 0.2, s)   # still lowering it
    lifted = spoon + [0.0, 0.0, 0.05]
    assert not put_down(lifted, [], plane, palm, up, 15.0, 0.2, s)          # in the air: it rises with the hand
    plate = rng.uniform([-0.1, -0.1, 0.045], [0.1, 0.1, 0.05], (2000, 3))   # a support 5 cm up: on the plate
    assert put_down(lifted, [plate], plane, palm, up, 15.0, 0.2, s)
    assert not put_down(spoon, [], plane, palm, np.full((21, 3), np.nan), 15.0, 0.2, s)  # hand not found


def test_an_object_the_hand_hides_wholly_moves_with_the_hands_keypoints(covered):
    f, hands, obj = covered
    s = TrackingSettings()
    p = MaskPropagator(f.rgb, f.depth, f.K, f.objects, PairFlows(f.rgb, DISFlow()), s.masks, s.lift, f.fps, hands)
    for t in range(1, f.T):
        p.step(t)
    held = [c[0].holder for c in p.contacts[1:]]
    errs = [pose_error(obj, h[0], t) for t, h in enumerate(p.history)]
    print("holder per frame:", held)
    print("cup pose error per frame (mm):", " ".join(f"{1000 * e:.1f}" for e in errs))
    assert "right_hand" in held[5:12]                                      # taken while the hand covers it
    assert held[-1] is None                                                 # and left once the hand is gone
    assert max(errs[7:13]) < 0.006                                          # carried, turned, wholly hidden
    assert max(errs[13:]) < 0.006                                           # and left where it was put down
    assert max(pose_error(obj, h[1], 0) for h in p.history) < 0.002        # the other object never moved
    # the same frames without the keypoints: only the skin's depth tells the hand's motion
    _, poses = propagate_demo(f.rgb, f.depth, f.K, f.objects, s.masks, s.lift, PairFlows(f.rgb, DISFlow()), fps=f.fps)
    print(f"without keypoints: cup error after transport {1000 * pose_error(obj, poses['cup'][12], 12):.1f} mm")


def test_a_hand_letting_go_gives_no_motion_prior(covered):
    """While the holder's nearest joint is beyond ``held_contact_m`` (but within ``held_release_m``: still the
    holder) and it hides less than ``held_cover_fraction`` of the object, the hand lets go: its palm motion is no
    prior and the anchor is dropped, so the palm's motion then never reaches the object; hiding more (a fist
    around a thin spoon) or with ``held_letting_go_no_prior`` off it stays the prior."""
    f, hands, _ = covered
    s = TrackingSettings()
    p = MaskPropagator(f.rgb, f.depth, f.K, f.objects, PairFlows(f.rgb, DISFlow()), s.masks, s.lift, f.fps, hands)
    for t in range(1, 9):
        p.step(t)
    assert p.holder[0] == "right_hand"
    mid = 0.5 * (s.masks.held_contact_m + s.masks.held_release_m)
    little = 0.5 * s.masks.held_cover_fraction
    near = Contact("right_hand", 0.5 * s.masks.held_contact_m, False, little)
    hiding = Contact("right_hand", mid, False, 2 * s.masks.held_cover_fraction)   # a thin object in a fist
    band = Contact("right_hand", mid, False, little)
    assert p._prior(8, 0, near, p.poses[0], None) is not None and p.anchor[0] is not None
    assert p._prior(8, 0, hiding, p.poses[0], None) is not None and p.anchor[0] is not None
    assert p._prior(8, 0, band, p.poses[0], None) is None and p.anchor[0] is None
    p.s = dataclasses.replace(s.masks, held_letting_go_no_prior=False)
    assert p._prior(8, 0, band, p.poses[0], None) is not None


def test_a_released_object_stays_put_while_the_hand_leaves():
    f, _, obj = grasp_demo()
    s = TrackingSettings()
    for prior in (True, False):
        m = dataclasses.replace(s.masks, held_prior=prior)
        _, poses = propagate_demo(f.rgb, f.depth, f.K, f.objects, m, s.lift, PairFlows(f.rgb, DISFlow()), fps=f.fps)
        ts = [np.linalg.norm(poses["cup"][t][1] - poses["cup"][13][1]) for t in range(13, f.T)]
        print(f"prior {prior}: cup drift after the release (mm)", " ".join(f"{1000 * x:.2f}" for x in ts),
              f"error at the end {1000 * pose_error(obj, poses['cup'][-1], f.T - 1):.1f} mm")
        if prior:
            assert max(ts[2:]) < 0.0005          # once the hand is off (2 frames of leaving), not a ½ mm of drift
            assert pose_error(obj, poses["cup"][-1], f.T - 1) < 0.006
        assert max(pose_error(obj, h, 0) for h in poses["plate"]) < 0.002


def thin_carry(T: int = 20):
    """A 6 mm thin object carried 5.4 cm by a hand that covers it (:func:`covered_grasp`, slowing down onto it,
    no turn), put down at 13 and left: from frame 13 the palm keypoints rise 1 cm a frame."""
    f, hands, obj = covered_grasp(T, obj_height=0.006, hand_height=0.018,
                                  onto=((0, 3, 5, 13, 19), (0.11, 0.02, 0.0, 0.0, 0.2)), turn=0.0)
    hands["right_hand"][13:, :, 2] -= 0.01 * np.arange(1, T - 12)[:, None]
    return f, hands, obj


def test_an_object_put_down_keeps_its_pose_while_the_hand_that_put_it_there_leaves():
    f, hands, obj = thin_carry()
    s = TrackingSettings()
    p = MaskPropagator(f.rgb, f.depth, f.K, f.objects, PairFlows(f.rgb, DISFlow()), s.masks, s.lift, f.fps, hands)
    put = []
    for t in range(1, f.T):
        p.step(t)
        put.append(p.put_by[0])
    print("put down by, per frame:", put)
    down = [t + 1 for t, h in enumerate(put) if h == "right_hand"]
    assert down, "the carried object was never put down"
    first = down[0]
    for t in down[1:]:                                                     # frozen while that hand is near
        assert np.array_equal(p.history[t][0][1], p.history[first][0][1])
        assert np.array_equal(p.history[t][0][0], p.history[first][0][0])
    errs = [pose_error(obj, h[0], t) for t, h in enumerate(p.history)]
    print("object pose error per frame (mm):", " ".join(f"{1000 * e:.1f}" for e in errs))
    assert max(errs[first:]) - errs[first - 1] < 0.001                     # left where it was put down


def test_the_hand_that_put_an_object_down_has_left_it_only_once_seen_beyond_the_leave_distance():
    """After the put-down the object keeps its pose until the hand that put it there is seen with every joint
    farther than ``held_put_leave_m``; frames where its keypoints are lost (15-16, the hand 2-4 cm up) do not
    count as left."""
    from scipy.spatial import cKDTree

    T = 30
    f, hands, obj = covered_grasp(T, obj_height=0.006, hand_height=0.018,
                                  onto=((0, 3, 5, 13, 19), (0.11, 0.02, 0.0, 0.0, 0.2)), turn=0.0)
    J = hands["right_hand"]
    J[13:, :, 2] -= 0.01 * np.arange(1, T - 12)[:, None]                  # the palm rises 1 cm a frame
    J[15:17] = np.nan
    s = TrackingSettings()
    p = MaskPropagator(f.rgb, f.depth, f.K, f.objects, PairFlows(f.rgb, DISFlow()), s.masks, s.lift, f.fps, hands)
    put, dist = [None], [np.inf]
    for t in range(1, T):
        pose = p.poses[0]
        dist.append(joint_distance(J[t - 1], cKDTree(p.models[0] @ pose[0].T + pose[1])))   # as seen at t-1
        p.step(t)
        put.append(p.put_by[0])
    print("put down by:", put)
    print("hand distance (cm):", " ".join(f"{100 * d:.1f}" for d in dist))
    down = [t for t, h in enumerate(put) if h == "right_hand"]
    assert down and down[0] <= 15
    left = next(t for t in range(down[0] + 1, T) if np.isfinite(dist[t]) and dist[t] > s.masks.held_put_leave_m)
    assert all(put[t] == "right_hand" for t in range(down[0], left))       # lost keypoints (15-16) included
    assert all(put[t] is None for t in range(left, T))
    assert any(s.masks.held_release_m < dist[t] <= s.masks.held_put_leave_m for t in range(down[0], left))
    assert np.array_equal(p.history[-1][0][1], p.history[down[0]][0][1])   # it kept its pose


def test_the_holding_hands_depth_corrects_keypoints_that_drift_while_it_carries_the_object(covered):
    """Keypoints 1.5 cm off from frame 8 while the hand carries the cup: the palm motion alone carries the cup
    1.5 cm off; ICP of the hand's skin surface from the anchor frame onto the skin at t takes it back (the
    frames of the jump itself still follow it: the correction starts from the jumped palm motion)."""
    f, hands, obj = covered
    drift = {"right_hand": hands["right_hand"].copy()}
    drift["right_hand"][8:] += [0.015, 0.0, 0.0]
    s = TrackingSettings()
    errs = {}
    for icp in (False, True):
        m = dataclasses.replace(s.masks, held_hand_icp=icp, prop_refine_icp=False)
        p = MaskPropagator(f.rgb, f.depth, f.K, f.objects, PairFlows(f.rgb, DISFlow()), m, s.lift, f.fps, drift)
        for t in range(1, f.T):
            p.step(t)
        errs[icp] = [pose_error(obj, h[0], t) for t, h in enumerate(p.history)]
        print(f"hand ICP {icp}: cup error (mm)", " ".join(f"{1000 * e:.1f}" for e in errs[icp]))
    assert max(errs[True][10:]) < 0.005                  # back on it two frames after the jump, and left there
    assert min(errs[False][8:13]) > 0.012                 # the keypoints alone keep it off


def test_the_hidden_share_of_an_object_counts_skin_nearer_surfaces_and_no_depth_but_not_the_other_objects():
    zpred = np.full((4, 10), np.nan)
    zpred[:, :5] = 0.80                                   # the object's predicted silhouette: 20 px at 0.80 m
    depth = np.full((4, 10), 0.80)
    skin = np.zeros((4, 10), bool)
    skin[0, :5] = True                                    # row 0: a hand over it
    depth[1, :5] = 0.70                                   # row 1: something 10 cm nearer
    depth[2, :5] = 0.0                                    # row 2: no depth
    assert cover_fraction(depth, zpred, skin, 0.01, 0.1) == pytest.approx(0.75)
    others = np.zeros((4, 10), bool)
    others[1, :5] = True                                  # ... the nearer thing is another object (a tray above a mat)
    assert cover_fraction(depth, zpred, skin, 0.01, 0.1, others) == pytest.approx(0.5)
    assert cover_fraction(depth, np.full((4, 10), np.nan), skin, 0.01, 0.1) == 0.0


def test_without_a_prior_a_motion_needs_evidence_and_an_object_showing_none_needs_the_margin():
    move = (np.eye(3), np.array([0.01, 0.0, 0.0]))
    assert pick([(40, move), (30, IDENTITY)], prior=None, margin=300, min_gain=12) is IDENTITY   # 10 px: noise
    assert pick([(45, move), (30, IDENTITY)], prior=None, margin=300, min_gain=12) is move       # 15 px: evidence
    # a mat at table height shows no evidence where it lies (0 px): 18 px beside it do not move it, 300 do
    assert pick([(18, move), (0, IDENTITY)], prior=None, margin=300, min_gain=12) is IDENTITY
    assert pick([(320, move), (0, IDENTITY)], prior=None, margin=300, min_gain=12) is move
    assert pick([(18, move)], prior=None, margin=300, min_gain=12) is move                 # nothing else scored
    assert needed_gain(0, 300, 12) == 300 and needed_gain(50, 300, 12) == 12
