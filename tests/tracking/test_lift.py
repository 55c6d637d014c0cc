"""Lifting pixels to 3-D: back-projection, depth windows, outliers, gap filling, smoothing."""
import numpy as np

from bikvil_shared.geometry import rotation_about
from bikvil_tracking.lift import (Nearest, backproject, fill_rigid, lift_tracks, lof_inliers, rigid_tracks, smooth,
                                  window_depth)
from bikvil_tracking.settings import LiftSettings

K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])


def test_backproject_inverts_projection():
    X = np.array([[0.1, -0.05, 0.8], [0.0, 0.0, 1.2]])
    uv = X[:, :2] / X[:, 2:] * 100 + [32, 24]
    np.testing.assert_allclose(backproject(uv, X[:, 2], K), X, atol=1e-12)


def test_window_depth_ignores_missing_and_other_objects():
    d = np.full((20, 20), 0.8, np.float32)
    d[10, 10] = 0.0                     # a hole right at the point
    d[9, 9] = 5.0                       # a flying pixel
    mask = np.ones((20, 20), bool)
    mask[:, 12:] = False
    d[:, 12:] = 0.3                     # another object next to it
    z = window_depth(d, np.array([[10.0, 10.0], [11.4, 10.0], [3.0, 3.0]]), 2, 0.05, mask)
    np.testing.assert_allclose(z, [0.8, 0.8, 0.8])
    assert np.isnan(window_depth(np.zeros((20, 20), np.float32), np.array([[5.0, 5.0]]), 2, 0.05))[0]


def test_local_outlier_factor_flags_a_far_point():
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 0.01, (60, 3))
    pts[7] = [0.2, 0.2, 0.2]
    keep = lof_inliers(pts, LiftSettings())
    assert not keep[7] and keep.sum() >= 55


def test_fill_rigid_recovers_occluded_points_of_a_moving_body():
    rng = np.random.default_rng(1)
    P, T = 40, 10
    body = rng.uniform(-0.05, 0.05, (P, 3))
    xyz = np.stack([body @ rotation_about([0, 0, 1], 0.05 * t).T + [0.01 * t, 0, 0.7] for t in range(T)])
    valid = np.ones((T, P), bool)
    valid[4:, :10] = False                     # 10 points occluded from frame 4
    noisy = xyz.copy()
    noisy[~valid] = np.nan
    filled = fill_rigid(noisy, valid, LiftSettings())
    np.testing.assert_allclose(filled, xyz, atol=1e-9)


def test_points_hidden_from_the_start_follow_the_rigid_motion_from_their_registered_place():
    """Points another demo fixed but this view never shows (the far side of a turned kettle) get their frame-0
    place from the registration and then move with the body; they never count as valid."""
    rng = np.random.default_rng(2)
    P, T = 50, 9
    body = rng.uniform(-0.05, 0.05, (P, 3))
    xyz = np.stack([body @ rotation_about([0, 1, 0], 0.08 * t).T + [0.01 * t, -0.005 * t, 0.7] for t in range(T)])
    valid = np.ones((T, P), bool)
    valid[:, :12] = False                       # never seen
    hidden0 = np.full((P, 3), np.nan)
    hidden0[:12] = xyz[0, :12]
    seen = np.where(valid[..., None], xyz, np.nan)
    for replace in (True, False):
        out, ok = rigid_tracks(seen, valid, LiftSettings(rigid_replace=replace), None, hidden0)
        np.testing.assert_allclose(out, xyz, atol=1e-9)
        assert not ok[:, :12].any()
    out, _ = rigid_tracks(seen, valid, LiftSettings())
    assert np.isnan(out[:, :12]).all()          # without a registered place there is none to give


def test_points_dragged_by_an_occluder_are_corrected_and_flagged():
    """A hand sliding over a still object drags a third of its tracked points along: still 'valid' for the flow,
    they must come back onto the object (rigid motion by RANSAC) and be flagged as outliers."""
    rng = np.random.default_rng(3)
    P, T = 60, 12
    body = rng.uniform(-0.04, 0.04, (P, 3))
    xyz = np.stack([body @ rotation_about([0, 0, 1], 0.03 * t).T + [0.004 * t, 0, 0.7] for t in range(T)])
    seen = xyz.copy()
    drag = np.arange(20)
    for t in range(3, T):
        seen[t, drag] += [0.015 * (t - 2), 0.01 * (t - 2), 0]   # follow the hand, not the object
    valid = np.ones((T, P), bool)
    out, ok = rigid_tracks(seen, valid, LiftSettings())
    np.testing.assert_allclose(out, xyz, atol=1e-6)
    assert not ok[4:, drag].any() and ok[:, 20:].all()
    plain = LiftSettings(rigid_replace=False, rigid_ransac_trials=0)
    assert np.abs(fill_rigid(seen, valid, plain) - xyz).max() > 0.05   # without the rigid prior they stay wrong


def test_icp_follows_a_body_whose_tracks_are_lost_even_with_points_never_seen():
    """No valid track from frame 3 on (a thin object under the hand): the masked depth cloud moves it on, also
    when some points never had a position (NaN reference)."""
    P, T = 80, 6
    body = np.random.default_rng(4).uniform(-0.04, 0.04, (P, 3)) * [1, 0.4, 0.2]
    xyz = np.stack([body + [0.01 * t, 0, 0.7] for t in range(T)])
    valid = np.zeros((T, P), bool)
    valid[:3, 5:] = True                      # points 0-4 are never seen
    clouds = [xyz[t, 20:] for t in range(T)]   # the depth camera sees only part of it
    out, _ = rigid_tracks(np.where(valid[..., None], xyz, np.nan), valid, LiftSettings(), clouds)
    np.testing.assert_allclose(out[5, 5:].mean(axis=0), xyz[5, 5:].mean(axis=0), atol=2e-3)
    assert np.isfinite(out[:, 5:]).all() and np.isnan(out[:, :5]).all()   # never seen: no position to give


def test_a_still_object_under_a_hand_stays_put():
    """A still object whose tracks are all lost (a hand covers it): a sliver of it in the depth (5 % of what frame
    0 showed) or a nearly complete but noisy view must not move it — ICP on either would make it jitter."""
    rng = np.random.default_rng(5)
    P, T = 80, 8
    body = rng.uniform(-0.04, 0.04, (P, 3)) * [1, 0.4, 0.2] + [0, 0, 0.7]
    xyz = np.repeat(body[None], T, axis=0)
    valid = np.zeros((T, P), bool)
    valid[:2] = True
    clouds = [body] * 2 + [body[:4] + rng.normal(0, 0.003, (4, 3))] * 3 \
        + [body[:60] + rng.normal(0, 0.0003, (60, 3)) for _ in range(3)]
    out, _ = rigid_tracks(np.where(valid[..., None], xyz, np.nan), valid, LiftSettings(), clouds)
    np.testing.assert_allclose(out, xyz, atol=1e-9)


def test_smooth_reduces_noise_and_keeps_a_line():
    T = 30
    t = np.arange(T)[:, None, None] * np.array([0.01, 0, 0])
    line = t + np.zeros((T, 5, 3))
    np.testing.assert_allclose(smooth(line, LiftSettings()), line, atol=1e-12)
    noisy = line + np.random.default_rng(2).normal(0, 0.002, line.shape)
    assert np.abs(smooth(noisy, LiftSettings()) - line).mean() < 0.7 * np.abs(noisy - line).mean()
    assert smooth(line[:2], LiftSettings()).shape == (2, 5, 3)  # too short to smooth: unchanged


def test_lift_tracks_marks_missing_depth_invalid_and_fills_it():
    T, H, W = 5, 48, 64
    depth = np.full((T, H, W), 0.8, np.float32)
    depth[3, :, :] = 0.0
    depth[3, 0, 0] = 0.8                       # frame 3 has (almost) no depth
    uv = np.tile(np.array([[20.0, 20.0], [30.0, 25.0], [40.0, 10.0], [25.0, 30.0]], np.float32), (T, 1, 1))
    valid = np.ones((T, 4), bool)
    xyz, ok = lift_tracks(uv, valid, depth, K, LiftSettings())
    assert not ok[3].any() and ok[[0, 1, 2, 4]].all()
    assert np.isfinite(xyz).all()
    np.testing.assert_allclose(xyz[3, :, 2], 0.8, atol=1e-5)


def test_nearest_gives_the_closest_point_and_its_distance():
    rng = np.random.default_rng(3)
    pts, q = rng.uniform(-0.1, 0.1, (300, 3)), rng.uniform(-0.12, 0.12, (200, 3)).astype(np.float32)
    d, j = Nearest(pts).query(q)
    brute = np.linalg.norm(q[:, None, :].astype(float) - pts[None], axis=2)
    np.testing.assert_array_equal(j, brute.argmin(axis=1))
    np.testing.assert_allclose(d, brute.min(axis=1), rtol=1e-12)
