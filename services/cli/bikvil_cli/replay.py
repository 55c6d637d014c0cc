"""The reproduction video from the run that is judged: the controller's state stream replayed in MuJoCo.

Each ControllerState carries the joint positions ``q`` (the controller's joint order) and every object's pose
(robot base frame, in the perceived object's frame). The replay sets MuJoCo's joint and free-joint positions to
them — kinematics only, ``mj_forward``, no integration — and renders a frame every 1/fps s of the state's run
time ``t``; the objects are drawn with their true meshes put into the perceived frames
(:func:`.newscene.world_for_video`). Nothing is simulated a second time.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


class ReplayError(ValueError):
    """States that cannot be replayed (another robot's joints, no states)."""


def replay_video(states: list, scene, sd, path: Path, settings=None) -> Path:
    """Render ``states`` (ControllerState, in order) of a run in ``scene`` to an mp4 at ``path``.

    ``sd``: the synthetic demo the scene was rendered from (only for the objects' meshes). Raises
    :class:`bikvil_controller.render.RenderUnavailable` without an OpenGL backend, :class:`ReplayError` on
    states that do not fit the robot."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from bikvil_controller.mujoco_plant import MujocoPlant
    from bikvil_controller.render import VideoRecorder
    from bikvil_controller.robot import JOINT_NAMES, NQ, Robot

    from .newscene import world_for_video

    if not states:
        raise ReplayError("no controller state to replay")
    plant = MujocoPlant(Robot())
    plant.set_world(world_for_video(scene, sd))
    adr = {n: int(plant.model.joint(f"free_{n}").qposadr[0]) for n in plant.objects}
    rec = VideoRecorder(plant, str(path), settings)
    try:
        t0 = states[0].t
        for i, st in enumerate(states):
            if st.joint_names and tuple(st.joint_names) != JOINT_NAMES:
                raise ReplayError(f"state {i}: joints {st.joint_names[:3]}… are not this robot's")
            if len(st.q) != NQ:
                raise ReplayError(f"state {i}: {len(st.q)} joint positions, expected {NQ}")
            plant.data.qpos[:NQ] = st.q
            for name, pose in st.objects.items():
                if name in adr and len(pose) == 16:
                    T = np.asarray(pose, float).reshape(4, 4)
                    quat = np.zeros(4)
                    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3]).ravel())
                    plant.data.qpos[adr[name]:adr[name] + 7] = [*T[:3, 3], *quat]
            mujoco.mj_forward(plant.model, plant.data)
            plant.t = max(plant.t, st.t - t0)
            rec.capture()
    finally:
        rec.close()
    return path
