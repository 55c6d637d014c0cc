"""Tracking on a rendered synthetic demo (bikvil_synth) against its ground truth: 3-D error and mask IoU."""
import numpy as np
import pytest

import bikvil_synth.bundle_writer as synth

from bikvil_synth.world import generate  # noqa: E402
from bikvil_tracking.bundle_input import frames_from_bundle  # noqa: E402
from bikvil_tracking.masks import mask_iou, segment_demo  # noqa: E402
from bikvil_tracking.pipeline import track_demo  # noqa: E402
from bikvil_tracking.settings import TrackingSettings  # noqa: E402

STEP = 3  # every 3rd frame of the 15 fps demo (31 frames)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    sd = generate("place_spoon_1", 1, 0)[0]
    out = tmp_path_factory.mktemp("synth")
    path = synth.write_bundle(sd, out, fmt="dir", width=320, height=240, video=False, with_flow=False)
    truth = dict(np.load(out / f"{sd.demo}.truth.npz"))
    f = frames_from_bundle(path, step=STEP)
    start, stop = [int(x) for x in truth["segment"]]
    return f, truth, np.arange(start, stop, STEP)


def test_median_3d_error_of_tracked_candidate_points(rendered):
    f, truth, idx = rendered
    res = track_demo(f, TrackingSettings())
    errs = []
    for o in f.objects:
        pose = truth[f"poses_cam/{o}"][idx]                           # (T, 4, 4) object → camera
        can = res.tracks.canonical[o].to_numpy().astype(float)       # frame-0 points, camera frame
        local = (np.linalg.inv(pose[0]) @ np.c_[can, np.ones(len(can))].T).T[:, :3]
        gt = np.einsum("tij,pj->tpi", pose[:, :3, :3], local) + pose[:, None, :3, 3]
        e = np.linalg.norm(res.tracks.points[o].to_numpy() - gt, axis=-1)
        errs.append(e.ravel())
        print(f"place_spoon_1 {o}: median 3-D error {1000 * np.median(e):.1f} mm, 90th percentile "
              f"{1000 * np.percentile(e, 90):.1f} mm, valid {res.tracks.valid[o].to_numpy().mean():.2f} "
              f"({f.T} frames at {f.camera.width}x{f.camera.height})")
    med = float(np.median(np.concatenate(errs)))
    print(f"place_spoon_1 all objects: median 3-D error {1000 * med:.1f} mm")
    assert med < 0.008  # goal 5 mm; margin for changes of the synthetic world


def test_depth_masks_against_rendered_masks(rendered):
    f, _, _ = rendered
    ids = segment_demo(f.depth[:6], f.K, f.objects, TrackingSettings().masks)
    for k, o in enumerate(f.objects):
        iou = float(np.median([mask_iou(ids[t] == k + 1, f.masks[t] == k + 1) for t in range(6)]))
        print(f"place_spoon_1 {o}: depth-mask IoU {iou:.2f}")
        assert iou > 0.4


def test_cli_tracks_a_bundle(tmp_path, monkeypatch):
    import typer
    from typer.testing import CliRunner

    from bikvil_tracking.cli import register

    sd = generate("place_spoon_1", 1, 0)[0]
    sd.poses = {k: v[:8] for k, v in sd.poses.items()}
    sd.hands = {k: v[:8] for k, v in sd.hands.items()}
    sd.segment = (0, 8)
    path = synth.write_bundle(sd, tmp_path, fmt="zip", width=320, height=240, video=False, with_flow=False)
    monkeypatch.setenv("BIKVIL_DATA_DIR", str(tmp_path / "data"))
    app = typer.Typer()
    register(app)
    r = CliRunner().invoke(app, ["tracking", "bundle", str(path), "--out", str(tmp_path / "o.npz"), "--step", "2"])
    assert r.exit_code == 0, r.output
    z = np.load(tmp_path / "o.npz")
    for o in ("spoon", "plate"):  # P = 300, or fewer when the object has fewer pixels (the spoon at 320x240)
        P = z[f"canonical/{o}"].shape[0]
        assert 10 < P <= 300 and z[f"points/{o}"].shape == (4, P, 3) and z[f"valid/{o}"].shape == (4, P)
    (tmp_path / "bad.zip").write_bytes(b"PK not a zip")
    r = CliRunner().invoke(app, ["tracking", "bundle", str(tmp_path / "bad.zip"), "--out", str(tmp_path / "x.npz")])
    assert r.exit_code == 2 and "error:" in r.output
