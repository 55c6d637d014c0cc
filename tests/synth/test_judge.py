"""The synthetic world's success judges (bikvil_synth.judge) on real synthetic scenes."""
import numpy as np
import pytest

from bikvil_proto.controller import ControllerState, Scene, SceneObject
from bikvil_shared.settings import SettingsError
from bikvil_synth.judge import JudgeSettings, judge_placement, judge_run, settings, true_poses
from bikvil_synth.snapshot import base_from_world
from bikvil_synth.world import generate_one


def _spoon_on_plate(sd, offset):
    """True poses (world frame) with the spoon's head moved ``offset`` (m, horizontal) from the plate centre."""
    insts = {o.name: o for o in sd.objects}
    P = {n: np.asarray(sd.poses[n][0], float) for n in insts}
    centre = P["plate"][:3, :3] @ insts["plate"].anchors["centre"] + P["plate"][:3, 3]
    head = P["spoon"][:3, :3] @ insts["spoon"].anchors["head_centre"] + P["spoon"][:3, 3]
    P["spoon"][:3, 3] += centre - head + np.asarray(offset, float)
    return P, insts


def test_placement_within_and_beyond_threshold():
    sd = generate_one("place_spoon_1", 1000, 0)
    P, insts = _spoon_on_plate(sd, [0.01, 0.0, 0.05])
    ok, d = judge_placement("place_spoon_1", P, insts)
    assert ok and d["spoon_head_to_plate_centre_m"] == pytest.approx(0.01, abs=1e-9)
    P, insts = _spoon_on_plate(sd, [0.03, 0.0, 0.0])
    assert judge_placement("place_spoon_1", P, insts)[0] is False
    assert judge_placement("place_spoon_1", P, insts, JudgeSettings(spoon_to_plate_m=0.05))[0] is True
    ok, d = judge_placement("place_spoon_1", {"plate": P["plate"]}, insts)
    assert ok is False and "no 'spoon'" in d["error"]
    assert judge_placement("stack_cups", P, insts) == (None, {})


def test_run_judged_from_the_perceived_frames():
    """The controller reports poses in the perceived object frames: an unmoved object's true pose is its
    initial true pose in the base frame, whatever frame perception chose."""
    sd = generate_one("place_spoon_1", 1000, 0)
    rng = np.random.default_rng(0)
    objs = []
    for o in sd.objects:
        T = np.eye(4)
        T[:3, 3] = rng.normal(size=3)
        objs.append(SceneObject(name=o.name, category=o.category, pose=T.ravel().tolist(), instance_seed=0))
    scene = Scene(objects=objs)
    reported = {o.name: o.pose for o in objs}
    got = true_poses(scene, reported, sd)
    for o in sd.objects:
        np.testing.assert_allclose(got[o.name], base_from_world() @ sd.poses[o.name][0], atol=1e-9)
    st = ControllerState(robot="armar6", state="failed", objects=reported)
    ok, d = judge_run("place_spoon_1", scene, [st], sd)
    assert ok is False and d["controller_state"] == "failed"
    assert judge_run("place_spoon_1", scene, [], sd)[0] is False


def test_thresholds_from_the_environment():
    assert settings({"BIKVIL_JUDGE_TRAY_TO_MAT_M": "0.04"}).tray_to_mat_m == 0.04
    with pytest.raises(SettingsError, match="BIKVIL_JUDGE_TRAY_TO_MAT_M"):
        settings({"BIKVIL_JUDGE_TRAY_TO_MAT_M": "near"})
