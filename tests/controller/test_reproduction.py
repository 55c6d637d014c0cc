"""Reproduction of tasks learned from synthetic demos (6 demos, ground-truth trajectories) on new scenes with
other object instances, with a success criterion per task (see reproduce.Judge)."""
import numpy as np
import pytest

import bikvil_learner.learn  # noqa: F401
import bikvil_synth.world  # noqa: F401

import reproduce as rp  # noqa: E402
from bikvil_controller.robot import Robot  # noqa: E402


@pytest.fixture(scope="module")
def robot():
    return Robot()


@pytest.mark.parametrize("task", ["place_spoon_5", "place_serving_tray", "place_spoon_banana"])
@pytest.mark.parametrize("k", [0, 1])
def test_placing_tasks_on_new_scenes(robot, task, k):
    ok, detail, c = rp.reproduce(task, k, robot)
    assert detail["limits_ok"] and not detail["failed"], detail
    assert ok, detail


def test_new_scenes_use_other_instances():
    s0, i0, _ = rp.new_scene("place_spoon_5", 0)
    from bikvil_synth.world import generate_one
    demo0 = generate_one("place_spoon_5", 0, rp.SEED)
    spoon_demo = next(o for o in demo0.objects if o.name == "spoon")
    assert not np.allclose(i0["spoon"].points, spoon_demo.points)  # another spoon instance ...
    assert np.allclose(i0["spoon"].canonical, spoon_demo.canonical)  # ... with the same correspondence


@pytest.mark.parametrize("k", [0, 1])
def test_pour_water(robot, k):
    """Learned from 10 demos (paper Fig. 1: p2p on the spout + p2c on the kettle in the cup frame, pose of the
    cup to the virtual cup): the p2c keypoints tilt the kettle while its spout is over the cup."""
    ok, detail, c = rp.reproduce("pour_water", k, robot)
    assert detail["limits_ok"] and not detail["failed"], detail
    kettle = [t for t in c.plans["right"].tasks + c.plans["left"].tasks if t.name.startswith("kettle->")]
    types = {t.constraint.type for t in kettle}
    assert {"p2p", "p2c"} <= types and len({t.keypoint for t in kettle}) >= 2, [t.name for t in kettle]
    assert detail["spout_over_cup"], detail
    assert detail["poured"] and detail["max_tilt_over_cup_deg"] > rp.POUR_TILT_DEG, detail
    assert ok, detail


@pytest.mark.parametrize("task", ["place_spoon_5", "place_serving_tray", "place_spoon_banana"])
def test_placing_in_mujoco(robot, task):
    from bikvil_controller.mujoco_plant import MujocoPlant

    plant = MujocoPlant(robot)
    ok, detail, c = rp.reproduce(task, 0, robot, plant=plant)
    assert detail["limits_ok"] and not detail["failed"], detail
    for name in c.world.objects:  # judge the physical outcome: released objects fell onto their targets
        c.world.set_pose(name, plant.object_pose(name))
    judge = rp.Judge(task)
    assert judge.success(c.world), judge.detail
