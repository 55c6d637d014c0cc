"""Masks from RGB-D alone through a grasp: hand removal, an arm merging with the held object cut at the hand,
each object's mask moved by its rigid motion (toy tabletop with a skin-coloured hand and a sleeve)."""
import dataclasses

import numpy as np
import pytest

from bikvil_tracking.flow import DISFlow, PairFlows
from bikvil_tracking.handmask import skin_mask
from bikvil_tracking.masks import DepthSegmenter, MaskError, mask_iou
from bikvil_tracking.pipeline import track_demo
from bikvil_tracking.propagate import MaskPropagator, propagate_demo
from bikvil_tracking.settings import TrackingSettings

from .hand_scene import grasp_demo
from .scene import box_points

HAND, SLEEVE = 3, 4


@pytest.fixture(scope="module")
def demo():
    return grasp_demo()


def test_skin_mask_finds_the_hand_and_not_the_objects(demo):
    f, ids, _ = demo
    s = TrackingSettings().masks
    for t in (0, 6, 10):
        skin = skin_mask(f.rgb[t], s, grow=False)
        hand = ids[t] == HAND
        assert skin[hand].mean() > 0.85                       # the hand is skin (its blended rim may not be)
        assert skin[(ids[t] == 1) | (ids[t] == 2)].mean() < 0.1  # the textured objects are not


def test_hand_over_the_object_is_removed_and_the_arm_cut_at_the_hand(demo):
    f, ids, _ = demo
    s = TrackingSettings().masks
    t = 6                                                    # the hand lies on the object, its sleeve to the border
    seg = DepthSegmenter(f.K, f.objects, s)
    # without hand removal, object + hand + sleeve are one depth cluster that touches the border: the object is lost
    with pytest.raises(MaskError, match="found 1 objects above the table, the bundle lists 2"):
        DepthSegmenter(f.K, f.objects, s).segment(f.depth[t])
    out = seg.segment(f.depth[t], skin_mask(f.rgb[t], s))
    cup = out == 1
    assert not (cup & ((ids[t] == HAND) | (ids[t] == SLEEVE))).any()
    assert mask_iou(cup, ids[t] == 1) > 0.85
    assert mask_iou(out == 2, ids[t] == 2) > 0.9


def test_masks_follow_the_object_through_grasp_transport_and_release(demo):
    f, ids, obj = demo
    s = TrackingSettings()
    out, poses = propagate_demo(f.rgb, f.depth, f.K, f.objects, s.masks, s.lift, PairFlows(f.rgb, DISFlow()))
    ious = [mask_iou(out[t] == 1, ids[t] == 1) for t in range(f.T)]
    print("cup mask IoU per frame:", " ".join(f"{x:.2f}" for x in ious))
    assert min(ious) > 0.6 and np.median(ious) > 0.85
    assert min(mask_iou(out[t] == 2, ids[t] == 2) for t in range(f.T)) > 0.85      # the still object stays
    assert not (np.isin(out, [1, 2]) & np.isin(ids, [HAND, SLEEVE])).any()          # never a hand or arm pixel
    # the propagated pose carries the object's frame-0 surface to where it truly is
    local = np.array([[-0.03, -0.02], [0.03, 0.02], [0.0, 0.0]])
    truth = box_points(obj, local)
    R, t = poses["cup"][-1]
    err = np.linalg.norm(truth[0] @ R.T + t - truth[-1], axis=1)
    assert err.max() < 0.006


def test_tracked_points_follow_the_held_object_without_masks(demo):
    f, _, obj = demo
    res = track_demo(f, TrackingSettings())
    x0 = res.tracks.points["cup"].to_numpy()[0].astype(float)
    # the object's true motion applied to the frame-0 points
    c0, c1 = obj.path[0], obj.path[-1]
    moved = x0.copy()
    moved[:, 0] += c1[0] - c0[0]
    moved[:, 1] += c1[1] - c0[1]
    err = np.linalg.norm(res.tracks.points["cup"].to_numpy()[-1] - moved, axis=1)
    print(f"cup after the grasp: median 3-D error {1000 * np.median(err):.1f} mm")
    assert np.median(err) < 0.012          # measured 7.2 mm (after the release, with the flow points)


def test_bundle_masks_are_not_used_unless_asked_for_and_the_setting_is_checked():
    from .scene import two_box_demo

    f, _ = two_box_demo(T=3)
    empty = f.masks * 0                         # masks that would refuse the demo if they were read
    res = track_demo(dataclasses.replace(f, masks=empty), TrackingSettings())
    assert all((res.masks[0] == i + 1).sum() > 100 for i in range(len(f.objects)))
    s = TrackingSettings()
    s.masks.mask_source = "bundle"
    with pytest.raises(ValueError, match="object cup: mask in frame 0 has 0 pixels"):
        track_demo(dataclasses.replace(f, masks=empty), s)
    with pytest.raises(ValueError, match="BIKVIL_TRACKING_MASK_SOURCE must be propagate, cluster or bundle"):
        TrackingSettings.from_env({"BIKVIL_TRACKING_MASK_SOURCE": "sam"})


def test_a_skin_coloured_object_is_found_in_frame_zero_when_the_hands_are_taken_out():
    """place_spoon_1 seed 4 demo_002 has a salmon plate: all of it is skin-coloured, so taking the hands' skin out
    leaves one object of two; frame 0 is segmented again with the skin kept (the arms touch the image border)."""
    from bikvil_synth.render import render_demo, scaled_K
    from bikvil_synth.world import generate_one

    sd = generate_one("place_spoon_1", 2, 4)
    fr = next(render_demo(sd, 320, 240, with_flow=False))
    s, K, names = TrackingSettings(), scaled_K(sd.camera, 320, 240), [o.name for o in sd.objects]
    plate = fr.mask == names.index("plate") + 1
    assert skin_mask(fr.rgb, s.masks)[plate].mean() > 0.9                 # the plate looks like skin
    with pytest.raises(MaskError, match="found 1 objects"):
        DepthSegmenter(K, names, s.masks).segment(fr.depth, skin_mask(fr.rgb, s.masks))
    p = MaskPropagator(fr.rgb[None], fr.depth[None], K, names, PairFlows(fr.rgb[None], DISFlow()), s.masks, s.lift)
    for k, name in enumerate(names):
        assert mask_iou(p.ids[0] == k + 1, fr.mask == k + 1) > 0.9, name
