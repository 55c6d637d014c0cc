"""Optical flow tracking: float coordinates, bilinear sampling, forward-backward check, occlusion."""
import numpy as np
import pytest

from bikvil_tracking.flow import DISFlow, inside, make_backend, sample_bilinear, track_points
from bikvil_tracking.raft import RAFTUnavailable
from bikvil_tracking.settings import FlowSettings
from scene import Box, camera, project, render, texture


def test_bilinear_sampling_is_exact_on_a_linear_field():
    H, W = 20, 30
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    field = np.stack([2 * u + 1, -v + 3], -1)
    pts = np.array([[3.25, 4.5], [10.75, 12.125], [0.0, 0.0]])
    got = sample_bilinear(field, pts)
    np.testing.assert_allclose(got, np.stack([2 * pts[:, 0] + 1, -pts[:, 1] + 3], -1), atol=1e-4)


def test_inside_handles_out_of_image_and_nan():
    m = np.zeros((10, 10), bool)
    m[2:5, 2:5] = True
    pts = np.array([[3.2, 3.4], [7.0, 7.0], [-1, 3], [np.nan, 2], [20, 2]])
    assert inside(m, pts).tolist() == [True, False, False, False, False]


def _pattern(T, W=160, H=120, speed=(0.9, 0.35)):
    """A textured card sliding over a textured table, and the true pixel track of points on it."""
    cam = camera(W, H)
    k = np.arange(T)
    z = 0.55
    path = np.stack([-0.05 + speed[0] * k * z / cam.fx, -0.02 + speed[1] * k * z / cam.fy, 0 * k], 1)
    box = Box("card", (0.12, 0.09), 0.05, path, texture(3, 48, 1.0))
    rgb, depth, masks = render([box], cam, T)
    g = np.stack(np.meshgrid(np.linspace(-0.04, 0.04, 5), np.linspace(-0.03, 0.03, 4)), -1).reshape(-1, 2)
    truth = np.zeros((T, len(g), 2))
    for t in range(T):
        X = np.c_[path[t, 0] + g[:, 0], path[t, 1] + g[:, 1], np.full(len(g), z)]
        truth[t] = project(X, cam)
    return rgb, masks == 1, truth


def test_float_tracking_drift_is_small_on_a_moving_texture():
    T = 20
    rgb, mask, truth = _pattern(T)
    uv, valid = track_points(rgb, {"card": truth[0].astype(np.float32)}, {"card": mask}, FlowSettings())
    err = np.linalg.norm(uv["card"] - truth, axis=-1)
    print(f"flow drift after {T - 1} frames: median {np.median(err[-1]):.2f} px")
    assert valid["card"].all()
    assert np.median(err[-1]) < 1.5
    # the truncating variant (integer pixels each frame) is measurably worse: floats matter
    dis, p = DISFlow(), truth[0].copy()
    for t in range(1, T):
        p = np.floor(p + sample_bilinear(dis(rgb[t - 1], rgb[t]), p))
    assert np.median(np.linalg.norm(p - truth[-1], axis=1)) > np.median(err[-1]) + 2


def test_points_leaving_the_mask_are_frozen_and_flagged():
    T = 8
    rgb, mask, truth = _pattern(T)
    masks = mask.copy()
    masks[4:, :, :80] = False  # the left half of the card is "occluded" from frame 4 on
    frozen = FlowSettings(follow_when_lost=False, reacquire=False)
    uv, valid = track_points(rgb, {"card": truth[0].astype(np.float32)}, {"card": masks}, frozen)
    left = truth[4, :, 0] < 78
    assert left.any() and (~left).any()
    assert not valid["card"][4:, left].any()
    assert valid["card"][:, ~left].all()
    np.testing.assert_array_equal(uv["card"][7, left], uv["card"][3, left])  # frozen at the last good position


def test_lost_points_follow_their_object_and_are_reacquired():
    T = 12
    rgb, mask, truth = _pattern(T)
    masks = mask.copy()
    masks[4:8, :, :80] = False  # the left half is occluded in frames 4..7, visible again from 8
    uv, valid = track_points(rgb, {"card": truth[0].astype(np.float32)}, {"card": masks}, FlowSettings())
    left = truth[7, :, 0] < 76                     # clear of the edge (masks are grown by 2 px)
    assert left.sum() >= 4
    assert not valid["card"][4:8, left].any()
    assert valid["card"][9:, left].all()          # back once visible
    err = np.linalg.norm(uv["card"] - truth, axis=-1)
    assert np.median(err[6, left]) < 1.0 and np.median(err[-1]) < 1.0  # carried along while lost


def test_forward_backward_check_rejects_inconsistent_flow():
    """A backend whose backward flow is not the inverse of its forward flow in the right half of the image."""
    H, W, T = 40, 60, 3
    rgb = np.zeros((T, H, W, 3), np.uint8)
    calls = []

    def backend(a, b):
        calls.append(1)
        f = np.zeros((H, W, 2), np.float32)
        f[..., 0] = 1.0
        if len(calls) % 2 == 0:              # backward call
            f[:, :30, 0] = -1.0              # consistent on the left
            f[:, 30:, 0] = 1.0               # inconsistent on the right (round trip +2 px)
        return f

    start = np.array([[10.0, 20.0], [40.0, 20.0]], np.float32)
    uv, valid = track_points(rgb, {"o": start}, None, FlowSettings(fb_max_px=1.0, follow_when_lost=False),
                             backend=backend)
    assert valid["o"][:, 0].all() and not valid["o"][1:, 1].any()
    np.testing.assert_allclose(uv["o"][2, 0], [12.0, 20.0])
    np.testing.assert_allclose(uv["o"][2, 1], [40.0, 20.0])  # frozen


def test_raft_backend_explains_what_is_missing(tmp_path):
    with pytest.raises(RAFTUnavailable, match="no weights file"):
        make_backend(FlowSettings(backend="raft"))
    with pytest.raises(RAFTUnavailable, match="does not exist"):
        make_backend(FlowSettings(backend="raft", raft_weights=str(tmp_path / "nope.pth")))
    w = tmp_path / "raft.pth"
    w.write_bytes(b"not weights")
    try:
        import torchvision  # noqa: F401
    except Exception:
        with pytest.raises(RAFTUnavailable, match="torch==2.14.1 torchvision==0.29.1"):
            make_backend(FlowSettings(backend="raft", raft_weights=str(w)))
    else:
        with pytest.raises(RAFTUnavailable, match="do not fit"):
            make_backend(FlowSettings(backend="raft", raft_weights=str(w)))
