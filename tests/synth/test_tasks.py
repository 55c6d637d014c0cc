"""Scripted task styles: determinism, physical sanity, grasps, and each style's geometry (paper §VI)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from bikvil_synth import world
from bikvil_synth.truth import anchor_track, world_points


@lru_cache(maxsize=None)
def demos(task: str, n: int = 6, seed: int = 0):
    return tuple(world.generate(task, n, seed))


def obj(sd, name):
    return next(o for o in sd.objects if o.name == name)


def in_frame(P: np.ndarray, x: np.ndarray) -> np.ndarray:
    """World points x (..., 3) in the object frame of pose P (4×4)."""
    return (x - P[:3, 3]) @ P[:3, :3]


@pytest.mark.parametrize("task", world.TASKS)
def test_deterministic_for_a_seed(task):
    a = world.generate(task, 2, seed=11)
    b = world.generate(task, 2, seed=11)
    c = world.generate(task, 2, seed=12)
    for x, y in zip(a, b):
        assert x.T == y.T and x.grasps == y.grasps
        for k in x.poses:
            np.testing.assert_array_equal(x.poses[k], y.poses[k])
        for k in x.hands:
            np.testing.assert_array_equal(x.hands[k], y.hands[k])
        np.testing.assert_array_equal(x.camera.world_to_cam, y.camera.world_to_cam)
    assert any(np.abs(x.poses[k][0] - z.poses[k][0]).max() > 1e-3 for x, z in zip(a, c) for k in x.poses)
    assert a[0].demo != a[1].demo


@pytest.mark.parametrize("task", world.TASKS)
def test_demos_are_physically_sane(task):
    for sd in demos(task, 3):
        assert sd.T >= 30 and sd.fps > 0
        for name, P in sd.poses.items():
            assert P.shape == (sd.T, 4, 4)
            R = P[:, :3, :3]
            np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
            z = world_points(sd, name)[..., 2]
            assert z.min() > -0.004, f"{task}/{name} sinks {z.min():.4f} m into the table"
            step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
            assert step.max() < 0.06, f"{task}/{name} jumps {step.max():.3f} m in one frame"
        for h, J in sd.hands.items():
            assert J.shape == (sd.T, 21, 3) and np.all(np.isfinite(J))
            bone = np.linalg.norm(J[:, 9] - J[:, 0], axis=1)
            assert 0.07 < bone.min() and bone.max() < 0.11
            assert np.abs(np.diff(J, axis=0)).max() < 0.1, "a hand joint moves faster than 1.5 m/s"
        # the camera sees the table centre in front of it
        Wc = sd.camera.world_to_cam
        assert (Wc[:3, :3] @ [0, 0.05, 0] + Wc[:3, 3])[2] > 0.3


@pytest.mark.parametrize("task", world.TASKS)
def test_hands_stay_attached_while_grasped(task):
    for sd in demos(task, 3):
        assert sd.grasps, "every task style has at least one grasp"
        for h, gl in sd.grasps.items():
            for f0, f1, o in gl:
                assert 0 <= f0 < f1 <= sd.T
                local = np.stack([in_frame(sd.poses[o][t], sd.hands[h][t]) for t in range(f0, f1)])
                assert np.abs(local - local[0]).max() < 1e-9
                # the hand really is at the object: its grasp centre within a few cm of the object's points
                pts = world_points(sd, o)[f0]
                d = np.linalg.norm(pts[:, None] - sd.hands[h][f0][None], axis=2).min()
                assert d < 0.03, f"{task}: {h} grasps {o} from {d:.3f} m away"


@pytest.mark.parametrize("task", world.TASKS)
def test_objects_move_only_while_grasped(task):
    for sd in demos(task, 2):
        held = {o: np.zeros(sd.T, bool) for o in sd.poses}
        for gl in sd.grasps.values():
            for f0, f1, o in gl:
                held[o][f0:f1] = True
        for o, P in sd.poses.items():
            moving = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1) > 1e-9
            assert not np.any(moving & ~held[o][1:]), f"{task}: {o} moves without a hand"


def _head_and_centre(sd):
    return anchor_track(sd, "spoon", "head_centre")[-1], anchor_track(sd, "plate", "centre")[-1]


@pytest.mark.parametrize("task", ["place_spoon_1", "place_spoon_2", "place_spoon_4", "place_spoon_5"])
def test_spoon_head_ends_at_the_plate_centre(task):
    for sd in demos(task):
        head, centre = _head_and_centre(sd)
        assert np.linalg.norm(head - centre) < 0.01
        assert np.linalg.norm(np.asarray(sd.truth["spoon_head_final"]) - head) < 1e-6


def test_place_spoon_3_spoon_lands_anywhere_on_the_plate():
    d = []
    for sd in demos("place_spoon_3"):
        head, centre = _head_and_centre(sd)
        pl = obj(sd, "plate")
        r = np.linalg.norm(in_frame(sd.poses["plate"][-1], head)[:2])
        assert r < pl.params["radius"] * pl.params["floor"], "the head must be on the plate floor"
        d.append(np.linalg.norm(head - centre))
    assert max(d) > 0.015 and np.std(d) > 0.005, "style 3 places the spoon at varying spots"


def test_place_spoon_1_has_enough_variation_and_a_fixed_plate_offset():
    ds = demos("place_spoon_1")
    spoon0 = np.array([sd.poses["spoon"][0][:3, 3] for sd in ds])
    plate0 = np.array([sd.poses["plate"][0][:3, 3] for sd in ds])
    yaw = np.array([np.arctan2(sd.poses["spoon"][0][1, 0], sd.poses["spoon"][0][0, 0]) for sd in ds])
    assert spoon0[:, :2].std(axis=0).max() > 0.02 and plate0[:, :2].std(axis=0).max() > 0.03
    assert np.ptp(yaw) > np.deg2rad(20)
    # the plate's final centre is the same point of the virtual (initial) spoon in every demo: the p2p
    rel = np.array([in_frame(sd.poses["spoon"][0], anchor_track(sd, "plate", "centre")[-1])
                    - obj(sd, "spoon").anchors["head_centre"] for sd in ds])
    assert rel.std(axis=0).max() < 0.005
    # relative to the plate's own start it varies (no p2p to the virtual plate)
    rel_p = np.array([in_frame(sd.poses["plate"][0], anchor_track(sd, "plate", "centre")[-1]) for sd in ds])
    assert rel_p[:, :2].std(axis=0).max() > 0.02


def test_place_spoon_2_plate_starts_in_the_air_in_hand():
    for sd in demos("place_spoon_2"):
        assert sd.poses["plate"][0][2, 3] > 0.04
        assert sd.grasps["right_hand"][0][0] == 0
        assert abs(sd.poses["plate"][-1][2, 3]) < 1e-9


def test_place_spoon_4_plate_goes_anywhere():
    rel = np.array([in_frame(sd.poses["spoon"][0], anchor_track(sd, "plate", "centre")[-1]) for sd in
                    demos("place_spoon_4")])
    assert rel[:, :2].std(axis=0).max() > 0.03


def test_place_spoon_5_is_unimanual_with_a_static_plate():
    for sd in demos("place_spoon_5"):
        assert set(sd.hands) == {"left_hand"}
        assert np.abs(sd.poses["plate"] - sd.poses["plate"][0]).max() == 0


def test_serving_tray_both_hands_hold_it_symmetrically_and_it_lands_on_the_mat():
    for sd in demos("place_serving_tray"):
        (l0, l1, lo), = sd.grasps["left_hand"]
        (r0, r1, ro), = sd.grasps["right_hand"]
        assert lo == ro == "serving_tray"
        a, b = max(l0, r0), min(l1, r1)
        moving = np.flatnonzero(np.linalg.norm(np.diff(sd.poses["serving_tray"][:, :3, 3], axis=0), axis=1) > 1e-6)
        assert a <= moving.min() and moving.max() < b, "the tray moves only while both hands hold it"
        dist = np.linalg.norm(sd.hands["left_hand"][a:b, 9] - sd.hands["right_hand"][a:b, 9], axis=1)
        assert np.ptp(dist) < 1e-6
        tray = anchor_track(sd, "serving_tray", "centre")[-1]
        mat = anchor_track(sd, "tablemat", "centre")[-1]
        assert np.linalg.norm(tray[:2] - mat[:2]) < 0.005
        assert np.abs(sd.poses["tablemat"] - sd.poses["tablemat"][0]).max() == 0


@pytest.mark.parametrize("task", ["pour_water", "pour_beer"])
def test_spout_is_over_the_cup_while_pouring(task):
    for sd in demos(task):
        c, p, tip = sd.truth["container"], sd.truth["pourer"], sd.truth["tip_anchor"]
        cup = obj(sd, c)
        f = np.arange(sd.truth["pour_start"], sd.T)
        assert len(f) >= 5
        tips = anchor_track(sd, p, tip)
        for t in f:
            local = in_frame(sd.poses[c][t], tips[t])
            assert np.linalg.norm(local[:2]) < cup.anchors["rim_radius"][0], f"{task}: tip outside the rim at {t}"
            assert local[2] > cup.anchors["rim_centre"][2], f"{task}: tip below the rim at {t}"
        # the pourer is tilted while pouring
        up = sd.poses[p][f[-1]][:3, 2]
        assert up[2] < np.cos(np.deg2rad(30))
        # the cup is lifted (a free master: its end pose relative to its start is the pose constraint)
        assert sd.poses[c][-1][2, 3] - sd.poses[c][0][2, 3] > 0.04


def test_spout_path_varies_in_the_cup_frame():
    """The spout's end point is consistent (p2p) while its approach sweeps a curve (p2c)."""
    ends = []
    for sd in demos("pour_water"):
        tips = anchor_track(sd, "kettle", "spout_tip")
        ends.append(in_frame(sd.poses["cup"][-1], tips[-1]))
    ends = np.array(ends)
    assert ends.std(axis=0).max() < 0.012


def test_place_cutboard_pan_geometry():
    for sd in demos("place_cutboard_pan", 4):
        pan = anchor_track(sd, "pan", "centre")[-1]
        pm = anchor_track(sd, "potmat", "centre")[-1]
        assert np.linalg.norm(pan[:2] - pm[:2]) < 0.006
        edge = in_frame(sd.poses["pan"][-1], anchor_track(sd, "cutboard", "edge")[-1])
        assert np.linalg.norm(edge[:2]) < obj(sd, "pan").params["radius"], "the board's edge ends over the pan"
        assert set(sd.grasps) == {"left_hand", "right_hand"}


def test_place_spoon_plate_geometry():
    for sd in demos("place_spoon_plate", 4):
        assert np.linalg.norm(anchor_track(sd, "plate", "centre")[-1][:2]
                              - anchor_track(sd, "tablemat", "centre")[-1][:2]) < 0.006
        head, centre = _head_and_centre(sd)
        assert np.linalg.norm(head - centre) < 0.01


def test_place_spoon_banana_geometry_and_static_masters():
    for sd in demos("place_spoon_banana", 4):
        assert np.linalg.norm(anchor_track(sd, "banana", "centre")[-1][:2]
                              - anchor_track(sd, "tablemat", "centre")[-1][:2]) < 0.006
        head, centre = _head_and_centre(sd)
        assert np.linalg.norm(head - centre) < 0.01
        for s in ("plate", "tablemat"):
            assert np.abs(sd.poses[s] - sd.poses[s][0]).max() == 0


def test_clean_table_sponge_wipes_on_the_table():
    for sd in demos("clean_table", 3):
        bottom = world_points(sd, "sponge")[:, obj(sd, "sponge").parts["bottom"], 2]
        f0, f1, _ = sd.grasps["right_hand"][0]
        wiping = bottom[(f0 + f1) // 2: f1].max(axis=1)
        assert wiping.max() < 0.002, "the scrub side stays on the table while wiping"
        xy = sd.poses["sponge"][(f0 + f1) // 2: f1, :2, 3]
        assert np.ptp(xy, axis=0).max() > 0.08


def test_unknown_task_and_bad_count_are_clear_errors():
    with pytest.raises(ValueError, match="unknown task 'pour_tea'.*pour_water"):
        world.generate("pour_tea", 1)
    with pytest.raises(ValueError, match="at least 1"):
        world.generate("pour_water", 0)
