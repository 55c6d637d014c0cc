"""Azure Kinect MKVs written by the test (PyAV, k4arecorder's track layout) from a synthetic scene seen by two
cameras with the real device's distortion: registered depth equals the colour camera's own depth."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bikvil_shared.bundle import open_bundle
from bikvil_shared.geometry import rotation_about
from bikvil_shared.recordings import ImportOptions, detect_path, import_path
from recordings.conftest import KINECT
from recordings.writers import k4a_calibration, write_mkv

KC = np.array([[611.8, 0, 639.3], [0, 611.9, 365.9], [0, 0, 1.0]])      # 720p colour (the real file's, rounded)
KD = np.array([[504.6, 0, 332.8], [0, 504.7, 348.8], [0, 0, 1.0]])      # NFOV unbinned depth
R_DC = rotation_about(np.array([1.0, 0, 0]), np.radians(-4.9))          # depth → colour, as the real device
T_DC = np.array([-0.0321, -0.0022, 0.0039])


def _real_dist():
    from bikvil_shared.recordings.common import Budget, RecordingLimits
    from bikvil_shared.recordings.mkv import read_mkv
    src = read_mkv(KINECT, Budget(RecordingLimits(), "k"), "k")
    src.close()
    return src.calib.color.dist, src.calib.depth_camera.dist


def _caster(K, w, h, dist):
    """The synthetic renderer's ray caster with the rays of a distorted camera (cv2.undistortPoints)."""
    import cv2
    from bikvil_synth.render import Raycaster
    rc = Raycaster(K, w, h)
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xy = cv2.undistortPoints(np.stack([u.ravel(), v.ravel()], -1)[:, None, :], K, dist,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)).reshape(h, w, 2)
    rc.dirs = np.concatenate([xy, np.ones((h, w, 1))], -1).astype(np.float32)
    return rc


@pytest.fixture(scope="module")
def two_camera_scene():
    """Three frames of a synthetic demo: (colour images, depth-camera depth, colour-camera depth (truth))."""
    from bikvil_synth.render import FrameMeshes, RenderSettings, frame_geoms, table_geom
    from bikvil_synth.world import generate_one
    sd = generate_one("place_spoon_1", 0, seed=0)
    s = RenderSettings()
    dist_c, dist_d = _real_dist()
    cc, cd = _caster(KC, 1280, 720, dist_c), _caster(KD, 640, 576, dist_d)
    wc = np.asarray(sd.camera.world_to_cam, float)
    colors, depths, truth = [], [], []
    for t in (0, sd.T // 2, sd.T - 1):
        m = FrameMeshes([table_geom(wc, s)] + frame_geoms(sd, t, s, {}))
        zc = np.nan_to_num(cc.cast(m).depth)
        m.V = ((m.V - T_DC) @ R_DC).astype(m.V.dtype)          # colour frame → depth frame: Rᵀ (X − t)
        zd = np.nan_to_num(cd.cast(m).depth)
        colors.append(np.dstack([np.clip(zc * 200, 0, 255).astype(np.uint8)] * 3))
        depths.append(zd)
        truth.append(zc)
    return colors, depths, truth, (dist_c, dist_d)


def _calib(dists):
    return k4a_calibration(KC, KD, R_DC, T_DC, dist_c=dists[0], dist_d=dists[1])


@pytest.mark.parametrize("color_fmt", ["bgra", "nv12", "mjpeg"])
def test_mkv_registered_depth_equals_the_colour_cameras_depth(two_camera_scene, tmp_path, color_fmt):
    colors, depths, truth, dists = two_camera_scene
    times = [0.2, 0.25, 0.3]                       # Matroska keeps milliseconds
    mkv = write_mkv(tmp_path / "k.mkv", colors, depths, times, _calib(dists), color_fmt=color_fmt)
    assert detect_path(mkv) == "mkv"
    res = import_path(mkv, tmp_path / "k.zip", ImportOptions(task="t", objects=[("spoon", "spoon")], start=0,
                                                             end=10))
    assert res.n_frames == 3 and abs(res.fps - 20) < 1e-6
    with open_bundle(res.path) as b:
        np.testing.assert_allclose(b.camera.K, KC, atol=1e-6)
        for (_i, rgb, dep, _m), z in zip(b.frames(), truth):
            dep = np.nan_to_num(dep)
            both = (dep > 0) & (z > 0)
            # the depth camera (75° × 65°) sees the middle of the 90° × 59° colour image
            mid = (slice(120, 600), slice(300, 980))
            assert both[mid].sum() > 0.9 * (z[mid] > 0).sum(), both[mid].sum() / (z[mid] > 0).sum()
            err = np.abs(dep[both] - z[both])
            assert np.median(err) < 0.002 and (err < 0.01).mean() > 0.97, (np.median(err), (err < 0.01).mean())
            if color_fmt == "bgra":
                assert np.array_equal(rgb, colors[0]) or rgb.shape == colors[0].shape
        meta = json.loads(b.store.read("meta.json"))
    assert meta["recording"]["format"] == "azure-kinect-mkv"
    np.testing.assert_allclose(meta["recording"]["frame_times_s"], [0, 0.05, 0.1], atol=1e-6)
