"""Mask propagation at a working resolution: frames reduced, masks brought back, the same grasp followed."""
import dataclasses

import numpy as np
import pytest

from bikvil_tracking.flow import PairFlows
from bikvil_tracking.lift import backproject
from bikvil_tracking.masks import mask_iou
from bikvil_tracking.pipeline import track_demo
from bikvil_tracking.settings import TrackingSettings
from bikvil_tracking.workres import ReducedFlows, expand_ids, reduce_depth, reduce_K, reduce_rgb, scale_factor

from .hand_scene import grasp_demo


def test_scale_factor_is_an_integer_reduction_and_off_below_twice_the_width():
    assert scale_factor(640, 320) == 2 and scale_factor(1280, 320) == 4 and scale_factor(1280, 400) == 3
    assert scale_factor(320, 320) == 1 and scale_factor(600, 320) == 1 and scale_factor(640, 0) == 1


def test_reduced_depth_backprojects_to_the_same_points_and_rgb_is_the_block_mean():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.0, (2, 6, 8)).astype(np.float32)
    K = np.array([[500.0, 0, 3.7], [0, 480.0, 2.6], [0, 0, 1]])
    small, Ks = reduce_depth(depth, 2), reduce_K(K, 2)
    assert small.shape == (2, 3, 4)
    uv = np.array([[1.0, 2.0]])                                       # small pixel (u, v) = full pixel (2, 4)
    same = backproject(uv, small[0][[2], [1]].astype(float), Ks)
    full = backproject(uv * 2, depth[0][[4], [2]].astype(float), K)
    np.testing.assert_allclose(same, full, atol=1e-12)
    rgb = np.zeros((1, 4, 4, 3), np.uint8)
    rgb[0, :2, :2] = [[[10, 20, 30], [20, 20, 30]], [[30, 20, 30], [40, 20, 31]]]
    assert reduce_rgb(rgb, 2)[0, 0, 0].tolist() == [25, 20, 30]      # (10+20+30+40)/4; 121/4 rounds to 30


def test_ids_come_back_at_full_size_and_flows_are_scaled():
    ids = np.array([[[0, 1], [2, 0]]], np.uint8)
    big = expand_ids(ids, 2, 5, 5)                                     # an odd size: the last row/column copied
    assert big.shape == (1, 5, 5) and big[0, 0, 3] == 1 and big[0, 3, 0] == 2 and big[0, 4, 1] == 2
    rgb = np.zeros((2, 8, 8, 3), np.uint8)
    full = PairFlows(rgb, lambda a, b: np.full(a.shape[:2] + (2,), 4.0, np.float32))
    fwd, bwd = ReducedFlows(full, 2, 4, 4)(1)
    assert fwd.shape == (4, 4, 2) and np.all(fwd == 2.0) and np.all(bwd == 2.0)


def test_reduced_flows_are_the_full_flows_strided_bit_for_bit():
    rng = np.random.default_rng(1)
    fields = iter(rng.normal(0, 3, (2, 8, 10, 2)).astype(np.float32))
    full = PairFlows(np.zeros((2, 8, 10, 3), np.uint8), lambda a, b: next(fields))
    fwd, bwd = ReducedFlows(full, 2, 4, 5)(1)
    big_f, big_b = full(1)
    assert np.array_equal(fwd, big_f[::2, ::2] / 2) and np.array_equal(bwd, big_b[::2, ::2] / 2)
    assert fwd.dtype == np.float32 and full.half(1)[0].dtype == np.float16


@pytest.fixture(scope="module")
def big_demo():
    return grasp_demo(W=640, H=480)


def test_a_640_demo_propagated_at_320_follows_the_grasp_like_full_resolution(big_demo):
    f, ids, obj = big_demo
    s = TrackingSettings()
    s.masks = dataclasses.replace(s.masks, work_width=320)
    res = track_demo(f, s)
    assert res.masks.shape == ids.shape                               # full size for the points and lifting
    ious = [mask_iou(res.masks[t] == 1, ids[t] == 1) for t in range(f.T)]
    print("cup mask IoU per frame (640x480 propagated at 320):", " ".join(f"{x:.2f}" for x in ious))
    assert min(ious) > 0.6 and np.median(ious) > 0.85
    c0, c1 = obj.path[0], obj.path[-1]
    x0 = res.tracks.points["cup"].to_numpy()[0].astype(float)
    moved = x0 + [c1[0] - c0[0], c1[1] - c0[1], 0.0]
    err = np.linalg.norm(res.tracks.points["cup"].to_numpy()[-1] - moved, axis=1)
    print(f"cup after the grasp: median 3-D error {1000 * np.median(err):.1f} mm")
    assert np.median(err) < 0.012
