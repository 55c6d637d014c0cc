"""Stereo bundles: a rendered textured scene seen by two cameras gives SGBM depth close to the rendered truth."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bikvil_shared.bundle import BundleError, StereoSettings, open_bundle
from bikvil_shared.bundle_write import StereoBundleWriter
from bikvil_synth.multiview import look_at
from bikvil_synth.render import FrameMeshes, Geom, Raycaster, RenderSettings, shade_flow, table_geom, transform

W, H, F, BASELINE = 256, 192, 200.0, 0.06
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]])
#: disparities here are 13-27 px; SGBM leaves the leftmost num_disparities columns empty
SGBM = StereoSettings(num_disparities=32)
META = {"task": "pour_water", "demo": "stereo_0", "fps": 30,
        "objects": [{"name": "block", "category": "cutboard"}]}


def intr() -> dict:
    return {"fx": F, "fy": F, "cx": K[0, 2], "cy": K[1, 2], "width": W, "height": H}


def block_geom(wc: np.ndarray) -> Geom:
    lo, hi = np.array([-0.08, -0.06, 0.0]), np.array([0.08, 0.06, 0.07])
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    Fc = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                   [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    C = np.tile([0.3, 0.5, 0.8], (8, 1))
    return Geom("block", transform(wc, V), Fc, C, V, mask_id=1, texture_amplitude=0.5, seed=3)


def render(wc: np.ndarray):
    s = RenderSettings(texture_amplitude=0.5, table_texture_amplitude=0.5)
    meshes = FrameMeshes([table_geom(wc, s), block_geom(wc)])
    hits = Raycaster(K, W, H).cast(meshes)
    light = wc[:3, :3] @ np.array([0.3, -0.4, 1.0])
    rgb, _ = shade_flow(hits, meshes, None, K, light / np.linalg.norm(light), s)
    return rgb, hits.depth, (hits.geom == 1).astype(np.uint8)


@pytest.fixture(scope="module")
def scene():
    left = look_at(np.array([0.0, -0.45, 0.45]), np.array([0.0, 0.0, 0.03]))
    right = left.copy()
    right[0, 3] -= BASELINE                      # right camera: +BASELINE along the left camera's x axis
    l_rgb, depth, mask = render(left)
    r_rgb, _, _ = render(right)
    return l_rgb, r_rgb, depth, mask


def write(tmp_path, scene, stereo: dict, n=2):
    l_rgb, r_rgb, _depth, mask = scene
    w = StereoBundleWriter(tmp_path / "st", META, stereo)
    for _ in range(n):
        w.add(l_rgb, r_rgb, mask)
    return w.close()


def check_depth(depth, truth, tol_rel):
    ok = np.isfinite(depth) & np.isfinite(truth)
    assert ok.mean() > 0.6, f"only {ok.mean():.0%} of pixels have stereo depth"
    rel = np.abs(depth[ok] - truth[ok]) / truth[ok]
    assert np.median(rel) < tol_rel, np.median(rel)
    assert np.mean(rel < 0.05) > 0.85


def test_stereo_depth_close_to_truth(tmp_path, scene):
    path = write(tmp_path, scene, {"left": intr(), "right": intr(), "baseline": BASELINE})
    with open_bundle(path, stereo=SGBM) as b:
        assert b.stereo is not None and b.n_frames == 2
        assert np.allclose(b.camera.K, K)
        i, rgb, depth, mask = next(b.frames())
        assert np.array_equal(rgb, scene[0]) and np.array_equal(mask, scene[3])
    check_depth(depth, scene[2], 0.015)    # measured: median 0.9 %, 87 % of pixels valid


def test_stereo_with_rotation_and_translation_rectifies(tmp_path, scene):
    path = write(tmp_path, scene, {"left": intr(), "right": {**intr(), "dist": [1e-4, 0, 0, 0, 0]},
                                   "R": np.eye(3).tolist(), "T": [-BASELINE, 0.0, 0.0]})
    with open_bundle(path, stereo=SGBM) as b:
        _, rgb, depth, _ = next(b.frames())
        Kr = b.camera.K
    assert abs(Kr[0, 0] - F) / F < 0.05             # the rectified camera is nearly the original one
    truth = scene[2]
    ok = np.isfinite(depth)
    assert ok.mean() > 0.5
    assert abs(np.nanmedian(depth) - np.nanmedian(truth)) / np.nanmedian(truth) < 0.05


def test_stereo_malformed(tmp_path, scene):
    path = write(tmp_path, scene, {"left": intr(), "right": intr(), "baseline": BASELINE})
    st = json.loads((path / "stereo.json").read_text())
    (path / "stereo.json").write_text(json.dumps({**st, "baseline": -0.1}))
    with pytest.raises(BundleError, match=r"stereo.json: key 'baseline' must be positive"):
        open_bundle(path)
    (path / "stereo.json").write_text(json.dumps({"left": intr(), "right": intr(), "R": [[1, 0], [0, 1]],
                                                  "T": [0, 0, 0]}))
    with pytest.raises(BundleError, match=r"stereo.json: key 'R'"):
        open_bundle(path)
    (path / "stereo.json").write_text(json.dumps({"left": intr(), "baseline": 0.1}))
    with pytest.raises(BundleError, match=r"stereo.json: key 'right' is missing"):
        open_bundle(path)
    (path / "stereo.json").write_text(json.dumps(st))
    (path / "right" / "000001.png").unlink()
    with pytest.raises(BundleError, match=r"frame counts differ \(left 2, right 1\)"):
        open_bundle(path)
