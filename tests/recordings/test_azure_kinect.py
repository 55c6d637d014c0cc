"""The real Azure Kinect capture (tests/data/azure-kinect: a mug on a table): calibration, registration, and the
mug found as one object standing on the table plane (tracking's own RANSAC plane and depth clustering)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bikvil_shared.bundle import open_bundle
from bikvil_shared.recordings import ImportOptions, import_path
from bikvil_shared.recordings.common import Budget, RecordingLimits, pair_frames
from bikvil_shared.recordings.mkv import read_mkv
from recordings.conftest import KINECT

CALIB = KINECT.parent / "calibration.json"


@pytest.fixture(scope="module")
def kinect_bundle(tmp_path_factory):
    out = tmp_path_factory.mktemp("k4a") / "mug.zip"
    res = import_path(KINECT, out, ImportOptions(task="mug_on_table", objects=[("mug", "cup")], start=0, end=1))
    with open_bundle(res.path) as b:
        (_i, rgb, depth, _m), = list(b.frames())
        return res, b.camera.K.copy(), rgb, np.nan_to_num(depth)


def _k4a_pinhole(params, binned, crop):
    """k4a's per-mode pinhole from normalised parameters (cx, cy, fx, fy first; corner-origin → centre-origin)."""
    (bw, bh), (ox, oy) = binned, crop
    return np.array([[params[2] * bw, 0, params[0] * bw - ox - 0.5], [0, params[3] * bh, params[1] * bh - oy - 0.5],
                     [0, 0, 1]])


def test_intrinsics_and_extrinsics_from_the_attachment_equal_the_calibration_file():
    src = read_mkv(KINECT, Budget(RecordingLimits(), "rec"), "rec")
    try:
        cams = {c["Purpose"]: c for c in json.loads(CALIB.read_text())["CalibrationInformation"]["Cameras"]}
        pc = cams["CALIBRATION_CameraPurposePhotoVideo"]["Intrinsics"]["ModelParameters"]
        pd = cams["CALIBRATION_CameraPurposeDepth"]["Intrinsics"]["ModelParameters"]
        # 720p colour: cut from the 1280×960 4:3 image, 120 rows off the top; NFOV unbinned depth: 640×576 of 1024²
        np.testing.assert_allclose(src.calib.color.K, _k4a_pinhole(pc, (1280, 960), (0, 120)), rtol=1e-12)
        np.testing.assert_allclose(src.calib.depth_camera.K, _k4a_pinhole(pd, (1024, 1024), (192, 180)), rtol=1e-12)
        np.testing.assert_allclose(src.calib.color.K[0, 0], 611.795, atol=1e-3)
        assert (src.calib.color.width, src.calib.color.height) == (1280, 720)
        assert (src.calib.depth_camera.width, src.calib.depth_camera.height) == (640, 576)
        # OpenCV order k1 k2 p1 p2 k3 k4 k5 k6 (the file stores ..., codx, cody, p2, p1)
        np.testing.assert_allclose(src.calib.color.dist, [pc[4], pc[5], pc[13], pc[12], pc[6], pc[7], pc[8], pc[9]])
        Rt = cams["CALIBRATION_CameraPurposePhotoVideo"]["Rt"]
        np.testing.assert_allclose(src.calib.R, np.reshape(Rt["Rotation"], (3, 3)), atol=1e-12)
        np.testing.assert_allclose(src.calib.t, Rt["Translation"], atol=1e-12)
        frames = list(pair_frames(src.events, 0.02, Budget(RecordingLimits(), "rec"), where="rec"))
    finally:
        src.close()
    assert len(frames) == 1 and abs(frames[0].t - 0.463945) < 1e-9 and frames[0].dt == 0
    assert frames[0].depth.shape == (576, 640) and frames[0].rgb.shape == (720, 1280, 3)


def test_registered_depth_lands_on_the_mug(kinect_bundle):
    """Along image rows, the mug's registered depth (0.15–0.5 m; the wall behind is ≥ 0.65 m) spans what the
    colour image shows: the handle's / body's right edge (largest brightness drop, found in the colour image)
    and the body's left edge (read off the colour image at three rows) within 8 px."""
    import cv2
    res, K, rgb, depth = kinect_bundle
    assert res.n_frames == 1 and depth.shape == rgb.shape[:2] == (720, 1280)
    g = cv2.GaussianBlur(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(float), (5, 5), 0)
    for y in range(460, 601, 20):
        row = depth[y, 150:650]
        mug = np.nonzero((row > 0.15) & (row < 0.5))[0] + 150
        right_colour = 480 + int(np.argmin(np.diff(g[y, 480:600])))
        assert abs(mug.max() - right_colour) <= 8, (y, mug.max(), right_colour)
        assert np.median(depth[y, mug.min() + 5:mug.min() + 40]) < 0.35      # the mug's front, ~0.27 m
        wall = depth[y, mug.min() - 60:mug.min() - 3]
        assert np.median(wall[wall > 0]) > 0.6          # the wall just left of it (or no depth: its shadow)
    for y, left_colour in ((400, 300), (500, 282), (600, 270)):
        row = depth[y, 150:650]
        mug = np.nonzero((row > 0.15) & (row < 0.5))[0] + 150
        assert abs(mug.min() - left_colour) <= 8, (y, mug.min(), left_colour)


def _table_plane(depth, K, s):
    """Tracking's RANSAC plane, repeated on what is left until a plane faces the camera's up (−y, within 45°: the
    camera stands upright); oriented so the camera is on its positive side."""
    from bikvil_tracking.masks import depth_points, fit_plane
    X = depth_points(depth, K)
    ok = (depth > 0) & (depth < s.max_depth_m)
    pts = X[::4, ::4][ok[::4, ::4]]
    rng = np.random.default_rng(0)
    for _ in range(6):
        n, d = fit_plane(pts, s, rng)
        if abs(n[1]) > np.cos(np.radians(45)):
            return (n, d) if d > 0 else (-n, -d)
        pts = pts[np.abs(pts @ n + d) > 2 * s.plane_inlier_m]
    raise AssertionError("no table plane")


def test_table_plane_found_and_mug_segmented_standing_on_it(kinect_bundle):
    from bikvil_tracking.masks import DepthSegmenter, depth_points
    from bikvil_tracking.settings import MaskSettings
    _res, K, _rgb, depth = kinect_bundle
    s = MaskSettings(max_depth_m=1.5, plane_inlier_m=0.005)
    n, d = _table_plane(depth, K, s)
    assert n[1] < -0.7                                    # the table's normal points up (camera −y)
    assert 0.02 < d < 0.15                                # the camera is a few cm above the table top
    seg = DepthSegmenter(K, ["mug"], s)
    seg.plane = (n, d)
    ids = seg.segment(depth)
    mug = ids == 1
    ys, xs = np.nonzero(mug)
    assert mug.sum() > 20000
    # the one object is the mug of the colour image (x 265–582, y 376–658 read off the colour frame)
    inside = (xs >= 255) & (xs <= 592) & (ys >= 366) & (ys <= 668)
    assert inside.mean() > 0.97
    h = depth_points(depth, K)[mug] @ n + d
    top, foot = np.percentile(h, 99), np.percentile(h, 1)
    assert 0.08 <= top <= 0.15, top                     # a mug's height
    assert foot < 0.015                                   # it stands on the table


def test_cli_imports_the_real_file_scaled(tmp_path):
    out = tmp_path / "mug.zip"
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "import", str(KINECT), "--out", str(out), "--task",
                        "mug", "--objects", "mug:cup", "--start", "0", "--end", "1", "--max-width", "640"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with open_bundle(out) as b:
        assert (b.camera.width, b.camera.height) == (640, 360)
        np.testing.assert_allclose(b.camera.fx, 611.795 / 2, atol=1e-3)
        (_i, rgb, depth, _m), = list(b.frames())
        assert rgb.shape == (360, 640, 3) and 0.5 < np.isfinite(depth).mean()
        assert b.meta.objects == [("mug", "cup")]


def test_the_mug_perceived_as_a_cup_stands_upright_on_the_table(kinect_bundle):
    """Scene perception on the real snapshot with a task whose model has one `cup` (the reference: pour_water's
    first synthetic demo): the mug is found and its pose stands upright on the table (its z axis, the
    reference's table normal, along the snapshot's table normal within 5°). The camera's pose in the base frame
    comes from the table (a robot has it from its kinematics): base z = the table normal, x = the camera's view
    along the table."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tracking"))
    from scene_truth import refs_and_points

    from bikvil_tracking.scene import perceive
    from bikvil_tracking.settings import TrackingSettings
    _res, K, rgb, depth = kinect_bundle
    s = TrackingSettings()
    s.masks.max_depth_m, s.masks.plane_inlier_m = 0.8, 0.005   # the table, not the wall 1-3 m behind the mug
    n, d = _table_plane(depth, K, s.masks)
    x = np.array([0.0, 0.0, 1.0]) - n[2] * n                      # the view direction along the table
    x /= np.linalg.norm(x)
    B = np.eye(4)
    B[:3, :3] = np.stack([x, np.cross(n, x), n])                  # rows: base axes in the camera frame
    B[:3, 3] = [0.0, 0.0, 0.9]
    _sd0, refs, _carry = refs_and_points("pour_water")
    p = perceive(rgb, depth, K, B, [("cup", "cup")], {"cup": refs["cup"]}, s=s)
    assert set(p.found) == {"cup"}
    pose = np.asarray(p.scene().objects[0].pose).reshape(4, 4)
    tilt = np.degrees(np.arccos(np.clip(pose[2, 2], -1, 1)))      # object z against base z = the table normal
    assert tilt < 5.0, f"the cup is tilted by {tilt:.1f}° against the table"
    mug = p.masks[p.found["cup"].cluster]
    ys, xs = np.nonzero(mug)
    inside = (xs >= 255) & (xs <= 592) & (ys >= 366) & (ys <= 668)   # the mug of the colour image
    assert inside.mean() > 0.9
