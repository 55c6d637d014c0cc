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


def test_render_reproduction_to_mp4(robot, tmp_path):
    """Optional rendering (MUJOCO_GL=egl): a short clip of a reproduction decodes as H.264."""
    import os
    if os.environ.get("MUJOCO_GL") not in ("egl", "osmesa"):
        import subprocess, sys
        code = ("import sys; sys.path.insert(0, %r); import test_mujoco as t; from bikvil_controller.robot import Robot;"
                " t._render(Robot(), %r)") % (os.path.dirname(__file__), str(tmp_path / "clip.mp4"))
        r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, MUJOCO_GL="egl"),
                           capture_output=True, text=True, timeout=120)
        if "RenderUnavailable" in r.stderr:
            pytest.skip(f"no EGL here: {r.stderr.strip().splitlines()[-1]}")
        assert r.returncode == 0, r.stderr
    else:
        _render(robot, str(tmp_path / "clip.mp4"))
    import av
    with av.open(str(tmp_path / "clip.mp4")) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) >= 10 and frames[0].shape == (240, 320, 3)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5  # the robot moved


def _render(robot, path):
    from bikvil_controller.render import VideoRecorder, VideoSettings
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    plant = MujocoPlant(robot)
    plant.set_world(world)
    rec = VideoRecorder(plant, path, VideoSettings(width=320, height=240, fps=10))
    run_offline(robot, model, world, plant, max_time=2.0, on_step=lambda c, r, p: rec.capture())
    rec.close()
