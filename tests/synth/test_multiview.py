"""Multi-view renders for descriptor training: file format, geometry and dense cross-instance correspondence."""
from __future__ import annotations

import numpy as np
import pytest

from bikvil_synth.multiview import ViewSettings, dense_canonical_map, render_view, render_views, sample_camera
from bikvil_synth.render import RenderSettings

import bikvil_shared.objects as objects
VS = ViewSettings(width=160, height=120)


def backproject_obj(view) -> np.ndarray:
    """Object-frame points (H, W, 3) of every pixel from depth, K and cam_to_obj."""
    K, d = view["K"], view["depth"]
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    X = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], -1)
    T = view["cam_to_obj"]
    return X @ T[:3, :3].T + T[:3, 3]


def test_files_keys_and_determinism(tmp_path):
    paths = render_views("cup", 2, 2, tmp_path / "a", seed=5, settings=VS)
    again = render_views("cup", 2, 2, tmp_path / "b", seed=5, settings=VS)
    assert [p.relative_to(tmp_path / "a") for p in paths] == [p.relative_to(tmp_path / "b") for p in again]
    assert str(paths[3].relative_to(tmp_path / "a")) == "cup/001/001.npz"
    assert (tmp_path / "a" / "cup" / "canonical.npz").exists()
    for p, q in zip(paths, again):
        a, b = np.load(p), np.load(q)
        assert set(a.files) == {"rgb", "depth", "mask", "K", "cam_to_obj", "xyz_canon", "points_px"}
        assert a["rgb"].shape == (120, 160, 3) and a["rgb"].dtype == np.uint8
        assert a["depth"].dtype == np.float32 and a["mask"].dtype == bool
        assert a["xyz_canon"].shape == (120, 160, 3) and a["points_px"].shape == (objects.N_POINTS, 2)
        assert np.array_equal(a["rgb"], b["rgb"])
        m = a["mask"]
        assert m.mean() > 0.05                                          # the object fills a good part
        assert np.array_equal(np.isfinite(a["xyz_canon"][..., 0]), m)  # NaN exactly off the object
        assert np.isfinite(a["depth"][m]).all()


def test_canonical_instance_maps_to_itself():
    canon = objects.canonical_instance("kettle")
    K, wc = sample_camera(canon, np.random.default_rng(0), VS)
    view = render_view(canon, canon.vertices, K, wc, VS, RenderSettings(), np.array([0.2, 0.1, 1.0]))
    m = view["mask"]
    X = backproject_obj(view)
    assert np.abs(view["xyz_canon"][m] - X[m]).max() < 1e-4    # xyz_canon = the seen point, object frame


@pytest.mark.parametrize("category", ["cup", "serving_tray"])   # shared topology, and the k-NN fallback
def test_candidate_points_land_on_their_canonical_position(category):
    rng = np.random.default_rng(11)
    canon = objects.canonical_instance(category)
    inst = objects.make_instance(category, rng)
    cv = dense_canonical_map(inst, canon)
    errs, n_vis = [], 0
    for _ in range(3):
        K, wc = sample_camera(inst, rng, VS)
        view = render_view(inst, cv, K, wc, VS, RenderSettings(), np.array([0.0, 0.0, 1.0]))
        px = view["points_px"]
        vis = np.isfinite(px[:, 0])
        n_vis += vis.sum()
        ui, vi = np.round(px[vis]).astype(int).T
        assert view["mask"][vi, ui].all()
        # the visible candidate point is where the depth says it is
        X = backproject_obj(view)[vi, ui]
        assert np.median(np.linalg.norm(X - inst.points[vis], axis=1)) < 0.004
        errs.append(np.linalg.norm(view["xyz_canon"][vi, ui] - inst.canonical[vis], axis=1))
    errs = np.concatenate(errs)
    assert n_vis > 100
    # one pixel is ~2-4 mm on the object here; the mapping itself adds little on top of that
    assert np.median(errs) < 0.006 and np.percentile(errs, 90) < 0.02, (np.median(errs), np.percentile(errs, 90))
