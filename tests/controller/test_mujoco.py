"""MuJoCo plant: same joint order, weld grasp switched at run time, table contacts."""
import numpy as np
import pytest

import handmade as hm
from bikvil_controller.mujoco_plant import MujocoPlant
from bikvil_controller.robot import URDF_JOINT_NAMES, Robot
from bikvil_controller.runner import run_offline


@pytest.fixture(scope="module")
def robot():
    return Robot()


def test_joint_order_and_tracking(robot):
    p = MujocoPlant(robot)
    assert tuple(p.model.joint(i).name for i in range(17)) == URDF_JOINT_NAMES
    p.reset(robot.home)
    dq = np.zeros(17)
    dq[5] = 0.3  # left Elb1
    for _ in range(50):
        p.command(dq, 0.01, {})
    q, _ = p.read()
    assert q[5] - robot.home[5] == pytest.approx(0.15, abs=0.02)
    assert np.abs(np.delete(q - robot.home, 5)).max() < 0.02


def test_weld_grasp_carries_and_release_drops_on_table(robot):
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    plant = MujocoPlant(robot)
    log = {}

    def watch(c, res, p):
        if "left:close" in res.events:
            log["grasp_z"] = p.object_pose("cube")[2, 3]
        if "left:open" in res.events:
            log["carried"] = p.object_pose("cube")[:3, 3].copy()
            log["est"] = c.world.objects["cube"].pose[:3, 3].copy()

    c = run_offline(robot, model, world, plant, on_step=watch)
    assert not c.failed
    assert np.linalg.norm(log["carried"] - log["est"]) < 0.01      # the weld made the cube follow the hand
    assert log["carried"][2] > log["grasp_z"] + 0.05                # ... lifted off the table
    end = plant.object_pose("cube")[:3, 3]
    plate = plant.object_pose("plate")[:3, 3]
    assert end[2] < log["carried"][2] - 0.03                        # released: it fell ...
    assert np.linalg.norm(end[:2] - plate[:2]) < 0.06 and end[2] > plate[2]  # ... onto the plate, not through
