"""The main job's video is the judged run's state stream replayed in MuJoCo (bikvil_cli.replay)."""
import av
import numpy as np
import pytest

from bikvil_proto import NDArray
from bikvil_proto.controller import ControllerState, Scene, SceneObject


def _scene():
    from bikvil_synth.snapshot import base_from_world
    from bikvil_synth.world import generate_one

    sd = generate_one("place_spoon_1", 1000, 0)
    Bw = base_from_world()
    objs = [SceneObject(name=o.name, category=o.category, pose=(Bw @ sd.poses[o.name][0]).ravel().tolist(),
                        points=NDArray.from_numpy(o.points.astype(np.float64))) for o in sd.objects]
    return Scene(objects=objs), sd


def test_replayed_states_make_the_video(tmp_path):
    from bikvil_cli.replay import ReplayError, replay_video
    from bikvil_controller.render import RenderUnavailable, VideoSettings
    from bikvil_controller.robot import JOINT_NAMES, NQ

    scene, sd = _scene()
    poses = {o.name: o.pose for o in scene.objects}
    lifted = dict(poses, spoon=(np.asarray(poses["spoon"]).reshape(4, 4) + np.pad(
        np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.1]]), ((0, 1), (0, 0)))).ravel().tolist())
    states = [ControllerState(robot="armar6", state="running", t=0.1 * k, joint_names=list(JOINT_NAMES),
                              q=[0.05 * k] * NQ, objects=lifted if k > 2 else poses) for k in range(5)]
    try:
        path = replay_video(states, scene, sd, tmp_path / "r.mp4", VideoSettings(width=160, height=120, fps=10))
    except RenderUnavailable as e:
        pytest.skip(f"no OpenGL backend here: {e}")
    with av.open(str(path)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == 5 and frames[0].shape == (120, 160, 3)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 0.5   # the arms and the spoon moved
    with pytest.raises(ReplayError, match="joint positions"):
        replay_video([ControllerState(robot="armar6", state="done", q=[0.0])], scene, sd, tmp_path / "bad.mp4")
    with pytest.raises(ReplayError, match="no controller state"):
        replay_video([], scene, sd, tmp_path / "none.mp4")
