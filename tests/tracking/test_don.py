"""Dense Object Nets: a tiny training run, held-out match accuracy, checkpoints, correspondences across demos."""
import dataclasses

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from bikvil_tracking.don.model import DonModelError, ModelCache, load_model
from bikvil_tracking.don.net import DescriptorNet
from bikvil_tracking.don.train import TrainSettings, train
from bikvil_tracking.don.views import ViewError, load_category, load_view
from bikvil_tracking.pipeline import track_demo
from bikvil_tracking.settings import TrackingSettings
from views import CANON, grid_points, tile_demo, to_canonical, write_views

SETTINGS = TrainSettings(epochs=8, steps_per_epoch=10, crop_size=32, seed=0, threads=1)


@pytest.fixture(scope="module")
def views_dir(tmp_path_factory):
    return write_views(tmp_path_factory.mktemp("views"), n_instances=2, n_views=8, f=110.0)


@pytest.fixture(scope="module")
def model(views_dir):
    return train(load_category(views_dir, "tile"), "tile", SETTINGS)


def test_held_out_match_accuracy_after_a_tiny_training_run(model):
    m = model.metrics
    print(f"DON tiny run: {m['train_seconds']:.1f} s, held-out match accuracy {m['test_match_accuracy']:.2f} "
          f"(median error {1000 * m['test_median_error_m']:.1f} mm, {m['test_n']} matches)")
    # chance (a random object pixel within 1 cm of the true point) is about 7 % on these tiles
    assert m["test_match_accuracy"] > 0.3
    assert model.point_descriptors.shape == (36, 8) and model.canonical.shape == (36, 3)
    np.testing.assert_allclose(model.canonical[:, :2], grid_points() * np.array(CANON), atol=0.004)


def test_checkpoint_round_trip_and_cache(model, views_dir, tmp_path):
    p = model.save(tmp_path / "tile.pt")
    back = load_model(p)
    v = load_view(next((views_dir / "tile" / "inst0").glob("*.npz")))
    assert back.crop_size == 32
    np.testing.assert_allclose(back.descriptors(v.rgb, v.depth, v.K, v.mask),
                               model.descriptors(v.rgb, v.depth, v.K, v.mask), atol=1e-5)
    with pytest.raises(ValueError, match="pass the object's mask"):
        model.descriptors(v.rgb)
    np.testing.assert_array_equal(back.point_descriptors, model.point_descriptors)
    cache = ModelCache(tmp_path)
    assert cache.get("tile").category == "tile" and cache.get("mug") is None
    torch.save(model.net.state_dict(), tmp_path / "bare.pt")  # a user's bare state dict
    user = load_model(tmp_path / "bare.pt", "tile")
    assert user.dim == 8 and user.point_descriptors is None


def test_bad_checkpoints_are_named(tmp_path):
    with pytest.raises(DonModelError, match="does not exist.*bikvil don train mug"):
        load_model(tmp_path / "mug.pt", "mug")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(DonModelError, match="junk.pt: not a readable torch checkpoint"):
        load_model(tmp_path / "junk.pt")
    torch.save({"format": "other-9"}, tmp_path / "fmt.pt")
    with pytest.raises(DonModelError, match="unknown checkpoint format 'other-9'"):
        load_model(tmp_path / "fmt.pt")
    torch.save({"conv.weight": torch.zeros(3)}, tmp_path / "wrong.pt")
    with pytest.raises(DonModelError, match="not a DescriptorNet state dict"):
        load_model(tmp_path / "wrong.pt")
    sd = DescriptorNet(dim=8, width=12).state_dict()
    sd["dec1.0.weight"] = torch.zeros(1, 1, 3, 3)
    torch.save(sd, tmp_path / "shape.pt")
    with pytest.raises(DonModelError, match="do not fit DescriptorNet"):
        load_model(tmp_path / "shape.pt")
    torch.save(DescriptorNet(dim=8, width=12, in_channels=5).state_dict(), tmp_path / "cin.pt")
    with pytest.raises(DonModelError, match="takes 5 input channels"):
        load_model(tmp_path / "cin.pt")
    rgb_net = DescriptorNet(dim=8, width=12)  # a format-1 checkpoint (whole RGB image) still loads
    torch.save({"format": "bikvil-don-1", "category": "tile", "dim": 8, "width": 12,
                "state_dict": rgb_net.state_dict()}, tmp_path / "v1.pt")
    old = load_model(tmp_path / "v1.pt")
    assert old.crop_size == 0 and old.descriptors(np.zeros((8, 8, 3), np.uint8)).shape == (8, 8, 8)
    torch.save({"format": "bikvil-don-2", "crop_size": 64, "state_dict": rgb_net.state_dict()}, tmp_path / "mix.pt")
    with pytest.raises(DonModelError, match="crop_size 64 does not fit a network of 3 input channels"):
        load_model(tmp_path / "mix.pt")


def test_bad_views_are_named(tmp_path):
    with pytest.raises(ViewError, match="no views found"):
        load_category(tmp_path, "tile")
    d = tmp_path / "tile" / "a"
    d.mkdir(parents=True)
    np.savez(d / "v0.npz", rgb=np.zeros((4, 4, 3), np.uint8), mask=np.zeros((4, 4), bool))
    with pytest.raises(ViewError, match=r"v0.npz: missing key\(s\) xyz_canon"):
        load_category(tmp_path, "tile")
    ok = dict(rgb=np.zeros((4, 4, 3), np.uint8), mask=np.ones((4, 4), bool), xyz_canon=np.zeros((4, 4, 3)))
    np.savez(d / "v0.npz", **ok, depth=np.ones((3, 4)), K=np.eye(3))
    with pytest.raises(ViewError, match=r"v0.npz: key depth \(3, 4\) does not match"):
        load_category(tmp_path, "tile")
    np.savez(d / "v0.npz", **ok, depth=np.ones((4, 4)))
    with pytest.raises(ViewError, match="v0.npz: keys depth and K come together"):
        load_category(tmp_path, "tile")
    with pytest.raises(ValueError, match="dim must be 3..16"):
        train([], "tile", TrainSettings(dim=32))


def test_correspondences_across_demos_by_descriptors(model):
    """Demo 1 fixes the canonical points; demo 2 (another instance, another pose) finds them by descriptors."""
    plain = dataclasses.replace(model, point_descriptors=None, canonical=None)
    s = TrackingSettings()
    s.don.n_points = 40
    f1, b1 = tile_demo(0, (-0.01, 0.0, 0.2), demo="d1")
    f2, b2 = tile_demo(1, (0.01, -0.005, -0.3), demo="d2")
    r1 = track_demo(f1, s, {"tile": plain})
    r2 = track_demo(f2, s, {"tile": plain}, r1.new_refs)
    assert not r2.new_refs
    np.testing.assert_array_equal(r2.tracks.canonical["tile"].to_numpy(), r1.tracks.canonical["tile"].to_numpy())
    c1 = to_canonical(b1, r1.tracks.points["tile"].to_numpy()[0])
    c2 = to_canonical(b2, r2.tracks.points["tile"].to_numpy()[0])
    err = np.linalg.norm(c1 - c2, axis=1)
    print(f"cross-demo correspondence error (canonical): median {1000 * np.median(err):.1f} mm")
    assert np.median(err) < 0.015  # tile is 80 x 60 mm; random pairs are ~35 mm apart


def test_known_canonical_point_set_is_found_in_a_demo(model):
    f, b = tile_demo(1, (0.0, 0.005, 0.4))
    r = track_demo(f, TrackingSettings(), {"tile": model})
    np.testing.assert_array_equal(r.tracks.canonical["tile"].to_numpy(), model.canonical)
    got = to_canonical(b, r.tracks.points["tile"].to_numpy()[0])
    err = np.linalg.norm(got - model.canonical[:, :2], axis=1)
    print(f"known canonical set: median error {1000 * np.median(err):.1f} mm")
    assert np.median(err) < 0.012


def test_cli_trains_with_progress_and_caches_weights(views_dir, tmp_path, monkeypatch):
    import typer

    from bikvil_tracking.cli import register

    monkeypatch.setenv("BIKVIL_DATA_DIR", str(tmp_path))
    app = typer.Typer()
    register(app)
    r = CliRunner().invoke(app, ["don", "train", "tile", "--data", str(views_dir), "--epochs", "2", "--threads", "1"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "don" / "tile.pt").is_file() and "held-out match accuracy" in r.output
    r = CliRunner().invoke(app, ["don", "eval", "tile", "--data", str(views_dir)])
    assert r.exit_code == 0 and "match accuracy" in r.output
    r = CliRunner().invoke(app, ["don", "train", "mug", "--data", str(tmp_path / "none")])
    assert r.exit_code == 2 and "no views found" in r.output


def test_object_crop_inputs_normals_and_pixel_mapping():
    from bikvil_tracking.don.inputs import CHANNELS, crop_input, depth_normals, mask_crop

    H, W = 40, 60
    K = np.array([[50.0, 0, 30], [0, 50.0, 20], [0, 0, 1]])
    mask = np.zeros((H, W), bool)
    mask[10:20, 20:50] = True                      # 10 × 30 px object
    n = depth_normals(np.full((H, W), 0.5, np.float32), K, mask)
    np.testing.assert_allclose(n[mask], [[0, 0, -1]] * int(mask.sum()), atol=1e-6)   # a fronto-parallel plane
    assert not n[~mask].any()
    crop = mask_crop(mask, 32, margin=1.0)
    assert crop.side == 30 and (crop.cv, crop.cu) == (14.5, 34.5)
    x = crop_input(np.full((H, W, 3), 255, np.uint8), n, mask, crop)
    assert x.shape == (CHANNELS, 32, 32) and x[6].sum() > 0.3 * 32 * 32   # the object fills the crop's width
    vi, ui, ok = crop.index(H, W)
    i, j, inside = crop.from_crop_index(vi[ok], ui[ok])
    assert inside.all() and np.abs(vi[ok] - vi[i, j]).max() <= 1 and np.abs(ui[ok] - ui[i, j]).max() <= 1
    uv = crop.to_crop(np.array([[34.5, 14.5]]))
    np.testing.assert_allclose(uv, [[15.5, 15.5]])
