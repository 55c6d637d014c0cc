"""Scene perception on rendered head-camera snapshots: a hand occluding an object, two objects of one category,
an object missing (a clear error naming it), a snapshot without depth (4xx through the real HTTP route), and
the full round trip HTTP → ingest → bus → tracking → Scene.

References are built from the first demo's frame-0 ground truth (its candidate points seen in that frame): the
reference is an input of scene perception here; the snapshot itself is perceived from RGB-D alone.
"""
from __future__ import annotations

import subprocess
import sys

import httpx
import numpy as np
import pytest
from helpers import free_port, wait_http

import bikvil_synth.render  # noqa: E402,F401

from bikvil_synth.snapshot import base_from_world, render_snapshot, write_snapshot  # noqa: E402
from bikvil_synth.world import generate_one  # noqa: E402
from bikvil_tracking.scene import SceneError, SceneSettings, perceive  # noqa: E402
from scene_truth import kp_error, objects_of, on_true_object, refs_and_points  # noqa: E402

TASK = "place_spoon_1"
#: keypoint error bound of these tests (m): the bench measures ≈ 2-8 mm on these scenes; 3 cm is the margin for
#: any machine (the rendering and the perception are deterministic, RANSAC is seeded)
KP_BOUND = 0.03


def test_objects_found_with_keypoints_under_a_hovering_hand():
    sd0, refs, carry = refs_and_points()
    sdn = generate_one(TASK, 1000, 0)
    full = render_snapshot(sdn)
    snap = render_snapshot(sdn, hand_over="plate")
    k = [o.name for o in sdn.objects].index("plate") + 1
    hidden = 1 - (snap.mask == k).sum() / (full.mask == k).sum()
    assert 0.05 < hidden < 0.6, f"the hand should hide part of the plate, hides {hidden:.0%}"
    p = perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera, objects_of(sd0), refs, carry=carry)
    assert set(p.found) == {"spoon", "plate"}
    for o in sdn.objects:
        assert on_true_object(p, o.name, snap, sdn.objects), o.name
        err = kp_error(p.found[o.name], snap, o, sdn.poses[o.name][0])
        assert err < KP_BOUND, f"{o.name}: keypoint error {err * 1000:.1f} mm"
    sc = p.scene()
    assert sc.base_from_world == [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    for o in sc.objects:
        T = np.asarray(o.pose).reshape(4, 4)
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6)
        assert o.points.to_numpy().shape == (300, 3)


def test_two_plates_the_one_that_keeps_the_first_demos_layout_is_taken():
    from bikvil_shared.objects import make_instance

    sd0, refs, carry = refs_and_points()
    sdn = generate_one(TASK, 1000, 0)
    other = make_instance("plate", np.random.default_rng(5), "plate_2")
    spoon = sdn.poses["spoon"][0][:3, 3]
    T = np.eye(4)
    T[:3, 3] = [np.clip(-spoon[0], -0.35, 0.35), 0.45, 0.0]  # far from the spoon, on the other side
    snap = render_snapshot(sdn, extra=((other, T),))
    p = perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera, objects_of(sd0), refs, carry=carry)
    fits = [c for c in p.costs["plate"] if c <= SceneSettings().max_cost]
    assert len(fits) == 2, p.costs          # both plates fit the plate's reference
    assert on_true_object(p, "plate", snap, snap.objects)
    assert on_true_object(p, "spoon", snap, snap.objects)


def test_an_object_missing_from_the_snapshot_is_named():
    sd0, refs, carry = refs_and_points()
    snap = render_snapshot(generate_one(TASK, 1000, 0), drop=("spoon",))
    with pytest.raises(SceneError, match="'spoon'.*not found in the snapshot"):
        perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera, objects_of(sd0), refs, carry=carry)


def test_no_depth_and_no_reference_are_refused_clearly():
    sd0, refs, _ = refs_and_points()
    snap = render_snapshot(generate_one(TASK, 1000, 0))
    with pytest.raises(SceneError, match="no depth"):
        perceive(snap.rgb, np.full_like(snap.depth, np.nan), snap.K, snap.base_from_camera, objects_of(sd0), refs)
    with pytest.raises(SceneError, match="'plate'.*no canonical reference"):
        perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera, objects_of(sd0), {"spoon": refs["spoon"]})


@pytest.fixture
def stack(bus_env, make_bus, tmp_path):
    """A real ingest process and a tracking service (in this process) on the test router, with the task's
    canonical references in tracking's store."""
    from bikvil_tracking.service import TrackingService
    from bikvil_tracking.store import CanonicalStore

    _, refs, _ = refs_and_points()
    root = tmp_path / "tracking-data"
    CanonicalStore(root / "tracking" / "canonical").commit(TASK, refs)
    svc = TrackingService(make_bus("tracking"), root=root).start()
    port = free_port()
    env = dict(bus_env, BIKVIL_INGEST_HOST="127.0.0.1", BIKVIL_INGEST_PORT=str(port), BIKVIL_LOG_LEVEL="WARNING")
    proc = subprocess.Popen([sys.executable, "-m", "bikvil_ingest"], env=env)
    url = f"http://127.0.0.1:{port}"
    wait_http(url, proc, 60)
    yield url
    proc.terminate()
    proc.wait(15)
    svc.stop()


def test_http_scene_round_trip_and_a_snapshot_without_depth_is_a_4xx(stack, tmp_path):
    sdn = generate_one(TASK, 1000, 0)
    snap = render_snapshot(sdn, hand_over="spoon")
    good = write_snapshot(snap, tmp_path, "snap")
    bad = write_snapshot(snap, tmp_path, "snap_nodepth", with_depth=False)
    r = httpx.post(f"{stack}/v1/scenes", data={"task": TASK}, files={"file": ("s.zip", bad.read_bytes())},
                   timeout=60)
    assert 400 <= r.status_code < 500 and r.json()["where"] == "depth" and "depth" in r.json()["message"], r.text
    r = httpx.post(f"{stack}/v1/scenes", data={"task": TASK}, timeout=60,
                   files={"rgb": ("rgb.png", b"not an image"), "camera": ("camera.json", b"{}")})
    assert r.status_code == 422, r.text
    r = httpx.post(f"{stack}/v1/scenes", data={"task": TASK}, files={"file": ("s.zip", good.read_bytes())},
                   timeout=180)
    assert r.status_code == 200, r.text
    sc = r.json()
    assert sc["type"] == "controller.scene.v1" and {o["name"] for o in sc["objects"]} == {"spoon", "plate"}
    truth = {o.name: (base_from_world() @ sdn.poses[o.name][0])[:3, 3] for o in sdn.objects}
    for o in sc["objects"]:
        pose = np.asarray(o["pose"]).reshape(4, 4)
        assert np.linalg.norm(pose[:2, 3] - truth[o["name"]][:2]) < 0.06, o["name"]   # centroid vs base point


def test_operator_cli_refuses_a_snapshot_without_depth_before_the_bus(tmp_path):
    import typer
    from typer.testing import CliRunner

    from bikvil_controller.cli import register

    app = typer.Typer()
    register(app)
    bad = write_snapshot(render_snapshot(generate_one(TASK, 1000, 0)), tmp_path, "nodepth", with_depth=False)
    r = CliRunner().invoke(app, ["control", "scene", "--snapshot", str(bad), "--task", TASK])
    assert r.exit_code != 0 and "depth" in r.output, r.output
    r = CliRunner().invoke(app, ["control", "scene", "--snapshot", str(bad)])
    assert r.exit_code != 0 and "--task" in r.output, r.output
