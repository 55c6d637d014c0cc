"""Object masks from depth: table plane, clusters above it, identities over time; the SAM plug-in point."""
import dataclasses

import numpy as np
import pytest

from bikvil_tracking.masks import DepthSegmenter, MaskError, fit_plane, mask_iou, segment_demo
from bikvil_tracking.sam import SamMasks, SamUnavailable
from bikvil_tracking.settings import MaskSettings
from scene import two_box_demo


def test_ransac_plane_on_a_tilted_table_with_clutter():
    rng = np.random.default_rng(0)
    n = np.array([0.0, -0.6, 0.8])
    xy = rng.uniform(-0.3, 0.3, (2000, 2))
    z = (0.7 + 0.6 * xy[:, 1]) / 0.8  # the table: n·X = 0.7
    pts = np.c_[xy, z]
    pts += rng.normal(0, 0.001, pts.shape)
    clutter = rng.uniform([-0.3, -0.3, 0.3], [0.3, 0.3, 0.8], (600, 3))
    nn, d = fit_plane(np.r_[pts, clutter], MaskSettings(), rng)
    assert abs(abs(nn @ n) - 1) < 1e-3
    assert nn[2] < 0  # towards the camera
    assert np.median(np.abs(pts @ nn + d)) < 0.002


def test_depth_masks_match_truth_and_keep_identity_while_moving():
    f, _ = two_box_demo(T=8)
    ids = segment_demo(f.depth, f.K, f.objects, MaskSettings())
    ious = [[mask_iou(ids[t] == k, f.masks[t] == k) for t in range(f.T)] for k in (1, 2)]
    print("mask IoU per object (min over frames):", [round(min(i), 3) for i in ious])
    assert min(min(i) for i in ious) > 0.9


def test_too_few_objects_above_the_table_is_named():
    f, _ = two_box_demo(T=1)
    seg = DepthSegmenter(f.K, ["a", "b", "c"], MaskSettings())
    with pytest.raises(MaskError, match="found 2 objects above the table, the bundle lists 3"):
        seg.segment(f.depth[0])


def test_sam_plug_in_reports_what_is_missing(tmp_path):
    with pytest.raises(SamUnavailable, match="does not exist"):
        SamMasks(str(tmp_path / "sam_vit_b.pth"))
    ck = tmp_path / "sam_vit_b.pth"
    ck.write_bytes(b"x")
    try:
        import segment_anything  # noqa: F401
    except ImportError:
        with pytest.raises(SamUnavailable, match="segment_anything is not installed"):
            SamMasks(str(ck))
    f, _ = two_box_demo(T=1)
    with pytest.raises(SamUnavailable):
        segment_demo(f.depth, f.K, f.objects, MaskSettings(sam_checkpoint=str(tmp_path / "missing.pth")), f.rgb)


@pytest.mark.parametrize("task", ["place_spoon_banana", "place_serving_tray"])
def test_frame_zero_finds_a_flat_table_mat_and_names_the_objects_as_the_bundle_lists_them(task):
    """A 3 mm table mat is below ``min_height_m``: with fewer 3-D clusters than objects the clusters above
    ``flat_height_m`` that the standing objects do not cover are the flat objects (a banana lying on the mat
    stays the banana); named left to right, flat ones last, as the synthetic world lists them."""
    from bikvil_synth.render import render_demo, scaled_K
    from bikvil_synth.world import generate_one
    from bikvil_tracking.handmask import skin_mask

    s = MaskSettings()
    for seed in (0, 1):
        sd = generate_one(task, 0, seed)
        fr = next(render_demo(sd, 320, 240, with_flow=False))
        names = [o.name for o in sd.objects]
        assert names[-1] == "tablemat"
        ids = DepthSegmenter(scaled_K(sd.camera, 320, 240), names, s).segment(fr.depth, skin_mask(fr.rgb, s))
        for k, name in enumerate(names):
            iou = mask_iou(ids == k + 1, fr.mask == k + 1)
            print(task, seed, name, f"IoU {iou:.2f}")
            assert iou > 0.9, (task, seed, name, iou)
        off = DepthSegmenter(scaled_K(sd.camera, 320, 240), names, dataclasses.replace(s, flat_height_m=0.0))
        with pytest.raises(MaskError, match=f"found {len(names) - 1} objects above the table"):
            off.segment(fr.depth, skin_mask(fr.rgb, s))


def test_what_an_object_encloses_is_filled_but_not_the_table_seen_through_a_handle():
    from bikvil_tracking.masks import fill_enclosed
    ring = np.zeros((40, 60), bool)
    ring[5:25, 5:25] = True
    ring[10:20, 10:20] = False                            # a loop (a handle) ...
    ring[5:25, 35:55] = True
    ring[10:20, 40:50] = False                            # ... and a plate's rim around its flat middle
    depth = np.full((40, 60), 0.90)
    depth[10:20, 10:20] = 1.15                            # the table 25 cm behind the handle
    depth[10:20, 40:50] = 0.91                            # the plate's floor, level with its rim
    out = fill_enclosed(ring, depth, 0.05)
    assert not out[10:20, 10:20].any() and out[10:20, 40:50].all() and (out & ring).sum() == ring.sum()
    assert fill_enclosed(ring)[10:20, 10:20].all()        # without depth: everything enclosed
    depth[10:20, 10:20] = 0.0                             # a hole without depth (a dark spot): filled
    assert fill_enclosed(ring, depth, 0.05)[10:20, 10:20].all()
