"""The tracking core end to end on exactly rendered scenes with ground truth."""
import dataclasses

import numpy as np
import pytest

from bikvil_tracking.pipeline import TrackingError, track_demo
from bikvil_tracking.settings import TrackingSettings
from scene import box_points, two_box_demo


def _errors(res, f, boxes):
    """Per object: (T, P) 3-D error of the tracks against the true motion of the frame-0 surface points."""
    out = {}
    for o, b in zip(f.objects, boxes):
        P = res.tracks.points[o].to_numpy()
        can = res.tracks.canonical[o].to_numpy()  # first demo: canonical = frame-0 points, camera frame
        cx, cy, yaw = b.path[0]
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = can[:, 0] - cx, can[:, 1] - cy
        truth = box_points(b, np.stack([c * dx + s * dy, -s * dx + c * dy], 1))
        out[o] = np.linalg.norm(P - truth, axis=-1)
    return out


@pytest.mark.parametrize("with_masks", [True, False], ids=["bundle-masks", "depth-masks"])
def test_median_3d_error_of_tracked_points(with_masks):
    f, boxes = two_box_demo(T=16, with_masks=with_masks)
    res = track_demo(f, TrackingSettings())
    err = _errors(res, f, boxes)
    for o, e in err.items():
        print(f"{o} ({'bundle' if with_masks else 'depth'} masks): median 3-D error {1000 * np.median(e):.2f} mm "
              f"over {f.T} frames, valid {res.tracks.valid[o].to_numpy().mean():.2f}")
        assert np.median(e) < 0.005
    t = res.tracks
    # the stage breakdown (bench_pipeline reads it from /metrics): every stage timed, the flows counted once
    assert set(res.timings) == {"masks", "points", "flow", "track", "lift"}
    assert all(v >= 0.0 for v in res.timings.values()) and res.timings["flow"] > 0.0
    assert t.points["cup"].shape == [16, 300, 3] and t.valid["cup"].shape == [16, 300]
    assert t.canonical["plate"].shape == [300, 3] and t.categories == {"cup": "cup", "plate": "plate"}
    np.testing.assert_allclose(t.time.to_numpy()[:2], [0, 1 / 15])


def test_tiny_mask_is_refused_with_the_object_named():
    f, _ = two_box_demo(T=3)
    m = f.masks.copy()
    m[m == 2] = 0
    m[0, 0, 0] = 2
    s = TrackingSettings()
    s.masks.mask_source = "bundle"       # the bundle's masks are used only when asked for
    with pytest.raises(TrackingError, match="object plate: mask in frame 0 has 1 pixels"):
        track_demo(dataclasses.replace(f, masks=m), s)


def test_second_demo_without_a_model_geometric_fallback_or_refusal():
    f, boxes = two_box_demo(T=3)
    first = track_demo(f, TrackingSettings())
    assert set(first.new_refs) == {"cup", "plate"} and first.new_refs["cup"].descriptors is None
    # the table normal of that demo's first frame is kept with the reference (the camera looks straight down)
    assert np.allclose(first.new_refs["cup"].up, [0.0, 0.0, -1.0], atol=1e-3)
    strict = TrackingSettings()
    strict.don.geometric_fallback = False
    with pytest.raises(TrackingError, match="need a DON model of category 'cup'.*bikvil don train cup"):
        track_demo(dataclasses.replace(f, demo="d1"), strict, refs=first.new_refs)
    # the fallback: the same boxes shifted by 2 cm in a second demo; points must land on the same box spots
    g, boxes2 = two_box_demo(T=3, demo="d1", shift=(0.02, -0.01))
    second = track_demo(g, TrackingSettings(), refs=first.new_refs)
    for o, b1, b2 in zip(f.objects, boxes, boxes2):
        a = second.tracks.points[o].to_numpy()[0] - np.r_[b2.path[0, :2], 0]   # box-centred positions
        c = first.tracks.points[o].to_numpy()[0] - np.r_[b1.path[0, :2], 0]
        err = np.linalg.norm((a - c)[:, :2], axis=1)
        print(f"geometric fallback {o}: median correspondence error {1000 * np.median(err):.1f} mm")
        assert np.median(err) < 0.005


def test_points_hidden_in_a_later_demo_get_their_registered_place_and_follow_the_object():
    """The first demo's reference holds points this view cannot show (here: 4 cm under the cup's top, seen from
    above). The geometric fallback gives them no pixel but their registered place, and tracking moves them with
    the cup instead of leaving them behind."""
    from bikvil_tracking.pipeline import frame0_up, geometric_match, object_masks

    f, _ = two_box_demo(T=6)
    ref = track_demo(f, TrackingSettings()).new_refs["cup"]
    under = ref.canonical[:60] + np.float32([0.0, 0.0, 0.04])
    ref = dataclasses.replace(ref, canonical=np.vstack([ref.canonical, under]))
    g, boxes2 = two_box_demo(T=6, demo="d1", shift=(0.02, -0.01))
    s = TrackingSettings()
    ids, _ = object_masks(g, s)
    uv, hidden = geometric_match(g, ids[0] == 1, ref, s, frame0_up(g, ids[0], s))
    assert np.isnan(uv[-60:]).all() and np.isfinite(uv[:-60]).all(axis=1).mean() > 0.95
    np.testing.assert_allclose(hidden[-60:], under + [0.02, -0.01, 0.0], atol=0.005)
    assert np.isnan(hidden[:-60]).all(axis=1).mean() > 0.95
    res = track_demo(g, s, refs={"cup": ref})
    pts = res.tracks.points["cup"].to_numpy()
    top = pts[:, :60]                                       # the points right above the hidden ones
    np.testing.assert_allclose(pts[:, -60:] - top, np.broadcast_to([0, 0, 0.04], top.shape), atol=0.006)
    assert not res.tracks.valid["cup"].to_numpy()[:, -60:].any()



def test_the_first_demo_tracked_again_gives_the_same_tracks():
    """Frames re-sent to a restarted tracker after it stored this demo's canonical points: the same points are
    sampled again (not registered to themselves), so the tracks are the first run's and no new reference comes."""
    import msgspec

    from bikvil_proto import encode
    from bikvil_proto.common import Header

    f, _ = two_box_demo(T=3)
    first = track_demo(f, TrackingSettings())
    again = track_demo(f, TrackingSettings(), refs=first.new_refs)
    assert again.new_refs == {}
    blank = Header(stamp=0.0)
    assert encode(msgspec.structs.replace(again.tracks, header=blank)) == \
        encode(msgspec.structs.replace(first.tracks, header=blank))


def test_the_first_demo_hands_its_references_over_after_frame_0_and_tracks_the_same():
    """``on_refs`` comes before the masks of frame 1 are propagated (the task's other demos may start), with
    exactly the references of the result; the tracks are those of a run without it."""
    import msgspec

    from bikvil_proto import encode
    from bikvil_proto.common import Header

    f, _ = two_box_demo(T=4, with_masks=False)
    events = []
    res = track_demo(f, TrackingSettings(), progress=lambda stage, done, total: events.append((stage, done)),
                     on_refs=lambda refs: events.append(("refs", refs)))
    handed = [e[1] for e in events if e[0] == "refs"]
    assert len(handed) == 1 and set(handed[0]) == set(f.objects) == set(res.new_refs)
    assert all(handed[0][o] is res.new_refs[o] for o in f.objects)
    masks_after = [d for s, d in events[events.index(("refs", handed[0])):] if s == "masks"]
    assert masks_after[:1] == [1]                          # frame 1 of the masks still to come
    plain = track_demo(f, TrackingSettings())
    blank = Header(stamp=0.0)
    assert encode(msgspec.structs.replace(res.tracks, header=blank)) == \
        encode(msgspec.structs.replace(plain.tracks, header=blank))
    again = []
    track_demo(f, TrackingSettings(), refs=res.new_refs, on_refs=again.append)
    assert again == [{}]                                   # a demo that fixes nothing says so at once
