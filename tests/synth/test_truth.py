"""Ground truth in the trajectory format (camera frame) and the expected learner results (paper)."""
from __future__ import annotations

import numpy as np
import pytest

from bikvil_shared import trajectory
from bikvil_synth import expectations, world
from bikvil_synth.expectations import CONSTRAINT_TYPES, STRATEGIES, expected
from bikvil_synth.truth import anchor_track, to_camera, to_demo, world_points


@pytest.fixture(scope="module")
def spoon_demos():
    return world.generate("place_spoon_1", 3, seed=4)


@pytest.mark.parametrize("task", world.TASKS)
def test_to_demo_is_a_valid_trajectory_and_round_trips(task, tmp_path):
    sd = world.generate_one(task, 0, seed=2)
    d = to_demo(sd)
    trajectory.validate(d)
    assert d.task == task and d.demo == sd.demo and d.T == sd.T
    assert set(d.points) == {o.name for o in sd.objects} and set(d.hands) == set(sd.hands)
    assert d.categories == {o.name: o.category for o in sd.objects}
    for name, p in d.points.items():
        assert p.dtype == np.float32 and p.shape == (sd.T, 300, 3)
        assert p[..., 2].min() > 0.1, "everything is in front of the camera"
    back = trajectory.load(trajectory.save(d, tmp_path / "x.npz"))
    for k in d.points:
        np.testing.assert_array_equal(back.points[k], d.points[k])
        np.testing.assert_array_equal(back.canonical[k], d.canonical[k])
    np.testing.assert_allclose(np.diff(d.time), 1 / sd.fps)


def test_camera_frame_is_opencv_and_consistent_with_the_intrinsics(spoon_demos):
    sd = spoon_demos[0]
    d = to_demo(sd)
    W = sd.camera.world_to_cam
    # back to the world: x_w = Rᵀ (x_c − t)
    world = (d.points["plate"][0] - W[:3, 3]) @ W[:3, :3]
    np.testing.assert_allclose(world, world_points(sd, "plate")[0], atol=1e-5)
    # OpenCV axes: the table's up direction points to image-up (−y) and away (+z is forward)
    up_cam = W[:3, :3] @ [0, 0, 1.0]
    assert up_cam[1] < -0.5
    # the objects project inside the image
    K = sd.camera.K
    uv = d.points["plate"][0] @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    assert 0 < uv[:, 0].min() and uv[:, 0].max() < sd.camera.width
    assert 0 < uv[:, 1].min() and uv[:, 1].max() < sd.camera.height


def test_resampling_keeps_the_end_points(spoon_demos):
    sd = spoon_demos[1]
    full, short = to_demo(sd), to_demo(sd, T=30)
    assert short.T == 30 and short.time[0] == 0
    np.testing.assert_allclose(short.time[-1], full.time[-1])
    for k in full.points:
        np.testing.assert_allclose(short.points[k][[0, -1]], full.points[k][[0, -1]], atol=1e-6)
    for k in full.hands:
        np.testing.assert_allclose(short.hands[k][[0, -1]], full.hands[k][[0, -1]], atol=1e-6)


def test_point_correspondence_across_demos(spoon_demos):
    """Point i is the same physical point: canonical shapes agree, and in the object frame the points are
    the instance's own (rigid), with every demo's spoon head points around its head anchor."""
    ds = [to_demo(sd) for sd in spoon_demos]
    for k in ("spoon", "plate"):
        for d in ds[1:]:
            np.testing.assert_array_equal(d.canonical[k], ds[0].canonical[k])
    for sd, d in zip(spoon_demos, ds):
        sp = next(o for o in sd.objects if o.name == "spoon")
        W = sd.camera.world_to_cam
        for t in (0, sd.T // 2, sd.T - 1):
            P = sd.poses["spoon"][t]
            world = (d.points["spoon"][t] - W[:3, 3]) @ W[:3, :3]
            local = (world - P[:3, 3]) @ P[:3, :3]
            np.testing.assert_allclose(local, sp.points, atol=1e-5)
        head = sp.points[sp.parts["head"]]
        assert np.linalg.norm(head.mean(0)[:2] - sp.anchors["head_centre"][:2]) < 0.01


def test_spoon_head_points_end_at_the_plate_centre_in_the_camera_frame(spoon_demos):
    for sd in spoon_demos:
        d = to_demo(sd)
        sp = next(o for o in sd.objects if o.name == "spoon")
        head_c = to_camera(sd, anchor_track(sd, "spoon", "head_centre")[-1])
        centre_c = to_camera(sd, anchor_track(sd, "plate", "centre")[-1])
        assert np.linalg.norm(head_c - centre_c) < 0.01
        # the head's candidate points surround the plate centre at the end
        head_pts = d.points["spoon"][-1][sp.parts["head"]]
        assert np.linalg.norm(head_pts.mean(0) - centre_c) < 0.012


def test_bad_arguments_are_clear_errors(spoon_demos):
    sd = spoon_demos[0]
    with pytest.raises(ValueError, match="T must be at least 2"):
        to_demo(sd, T=1)
    bad = world.generate_one("place_spoon_1", 0, 0)
    bad.segment = (50, 10)
    with pytest.raises(ValueError, match="segment"):
        to_demo(bad)
    with pytest.raises(ValueError, match="unknown task"):
        expected("place_spoon_9")


# ---------------------------------------------------------------- expectations


def _nodes(sd) -> set[str]:
    names = {o.name for o in sd.objects}
    return names | {expectations.v(n) for n in names}


@pytest.mark.parametrize("task", world.TASKS)
def test_expectations_are_well_formed_and_match_the_scripted_world(task):
    e = expected(task)
    assert set(e) >= {"edges", "grasps", "strategy", "dominant", "constraints", "not_edges"}
    assert e["strategy"] in STRATEGIES
    assert e["dominant"] in (None, "left_hand", "right_hand")
    assert not (e["edges"] & e["not_edges"]), "an edge cannot be both required and forbidden"
    assert not (e["truncated_in_paper"] & (e["edges"] | e["not_edges"]))
    sd = world.generate_one(task, 0, seed=1)
    nodes = _nodes(sd)
    for s, m in e["edges"] | e["not_edges"] | e["optional_edges"] | e["truncated_in_paper"]:
        assert s in nodes and m in nodes, f"{task}: edge ({s}, {m}) names an unknown object"
        assert not s.startswith("virtual_"), "virtual objects are never slaves"
    for pair, types in e["constraints"].items():
        assert pair in e["edges"] and types and types <= set(CONSTRAINT_TYPES)
    # the grasps the paper reports are exactly the grasps we script
    scripted = {(h, o) for h, gl in sd.grasps.items() for _, _, o in gl}
    assert scripted == e["grasps"]
    # the objects the paper treats as static never move in our demos, and the others do
    for name, P in sd.poses.items():
        moves = np.abs(P - P[0]).max() > 1e-6
        assert moves == (name not in e["static"]), f"{task}: {name} static={name in e['static']} but moves={moves}"
    if e["strategy"] == "tightly_coupled_symmetric":
        assert len({o for _, o in e["grasps"]}) == 1 and len(e["grasps"]) == 2
    if e["strategy"] == "uncoordinated_unimanual":
        assert len(e["grasps"]) == 1


def test_expectations_follow_the_paper_on_key_points():
    e = expected("pour_water")
    assert ("kettle", "cup") in e["edges"] and ("cup", "kettle") in e["not_edges"]
    assert e["constraints"][("kettle", "cup")] == {"p2p", "p2c"}
    assert e["constraints"][("cup", "virtual_cup")] == {"pose"}
    for k in range(1, 5):
        ek = expected(f"place_spoon_{k}")
        assert ("spoon", "plate") in ek["edges"] and ("plate", "spoon") in ek["not_edges"]
        assert ek["strategy"] == "loosely_coupled" and ek["dominant"] == "left_hand"
    assert expected("place_spoon_3")["not_constraints"][("spoon", "plate")] == {"p2p"}
    assert ("spoon", "virtual_plate") in expected("place_spoon_2")["not_edges"]
    assert expected("place_spoon_1", n_demos=3)["constraints"][("spoon", "virtual_spoon")] == {"p2p"}
    assert "p2l" in expected("place_spoon_1", n_demos=4)["constraints"][("spoon", "virtual_spoon")]
    tray = expected("place_serving_tray")
    assert tray["constraints"][("serving_tray", "tablemat")] == {"p2p", "p2P"}
    assert expected("place_spoon_banana")["strategy"] == "uncoordinated_bimanual"
    # a caller may mutate its copy without changing the next answer
    e["edges"].clear()
    assert expected("pour_water")["edges"]
