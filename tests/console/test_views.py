"""Pure parts of the live views: URDF forward kinematics (against the controller's Pinocchio model), its input
boundaries, and the Foxglove channel conversion shared with `bikvil export-foxglove`."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bikvil_proto import NDArray
from bikvil_proto.controller import ControllerState, Scene, SceneObject
from bikvil_shared import foxglove, topics, urdf


def test_forward_kinematics_equals_the_controllers_pinocchio_model():
    from bikvil_controller.robot import HOME_Q, JOINT_NAMES, Robot
    robot = Robot()
    tree, _ = foxglove.robot_model()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.clip(HOME_Q + rng.normal(0, 0.4, len(HOME_Q)), robot.lower, robot.upper)
        links = tree.link_poses(urdf.armar_q(list(JOINT_NAMES), list(q)))
        for side, suffix in (("left", "r0"), ("right", "r1")):
            T = links[f"hand_fixed_{suffix}"] @ np.r_[np.c_[np.eye(3), [0, 0, 0.03]], [[0, 0, 0, 1]]]
            assert np.allclose(T, robot.fk(q)[side], atol=1e-6)


def test_joint_names_and_bad_values():
    assert urdf.armar_joint("left_Sho2") == "arm_t34_joint_r0" and urdf.armar_joint("torso") == "torso_joint"
    with pytest.raises(ValueError, match="not a controller joint"):
        urdf.armar_joint("left_Knee")
    # unknown names and non-finite values are skipped, never put into a transform
    assert urdf.armar_q(["torso", "bogus", "left_Cla1"], [0.1, 1.0, float("nan")]) == {"torso_joint": 0.1}


@pytest.mark.parametrize("text, words", [
    ("<robot", "not valid XML"),
    ("<notrobot/>", "not <robot>"),
    ('<robot><link name="a"/><link name="b"/></robot>', "one root link"),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
     '<origin xyz="1 2" rpy="0 0 0"/></joint></robot>', "joint j origin xyz"),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/></joint></robot>',
     "lacks <parent> or <child>"),
])
def test_urdf_errors_name_the_element(text, words):
    with pytest.raises(urdf.URDFError, match=words):
        urdf.parse(text)


def test_clean_text_drops_stray_commas():
    assert urdf.clean_text('<origin rpy="1.5, 1.3 0.2" xyz="0,0 1"/>') == '<origin rpy="1.5 1.3 0.2" xyz="0 0 1"/>'


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis = rng.normal(size=3)
        R = urdf.axis_angle(axis, rng.uniform(-np.pi, np.pi))
        q = foxglove.quaternion(R)
        x, y, z, w = q["x"], q["y"], q["z"], q["w"]
        back = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert np.allclose(back, R, atol=1e-9)


def _scene(points):
    pose = np.eye(4)
    pose[:3, 3] = [0.1, 0.2, 0.0]
    return Scene(objects=[SceneObject(name="cup", category="cup", pose=pose.ravel().tolist(),
                                      points=NDArray.from_numpy(points))],
                 base_from_world=np.eye(4).ravel().tolist())


def test_state_views_transforms_entities_and_description():
    conv = foxglove.FoxgloveChannels()
    pts = np.random.default_rng(1).normal(0, 0.02, (7, 3))
    conv.convert(str(topics.CONTROLLER_SCENE.key(robot="r")), _scene(pts), 1)
    moved = np.eye(4)
    moved[:3, 3] = [0.5, 0.0, 1.0]
    st = ControllerState(robot="r", state="running", joint_names=["torso"], q=[-0.1],
                         tcp={"left": np.eye(4).ravel().tolist()}, objects={"cup": moved.ravel().tolist(),
                                                                            "bad": [float("nan")] * 16})
    outs = {o.topic: o for o in conv.convert(str(topics.CONTROLLER_STATE.key(robot="r")), st, 5)}
    key = str(topics.CONTROLLER_STATE.key(robot="r"))
    assert outs[key].name == ControllerState.__struct_config__.tag
    assert json.loads(outs[f"{key}/robot_description"].data)["data"].lstrip().startswith(("<?xml", "<robot"))
    tf = {t["child_frame_id"]: t for t in json.loads(outs[f"{key}/tf"].data)["transforms"]}
    assert tf["torso"]["translation"]["z"] != pytest.approx(0.0) and "object/bad" not in tf
    assert tf["object/cup"]["translation"] == {"x": 0.5, "y": 0.0, "z": 1.0}
    ents = {e["id"]: e for e in json.loads(outs[f"{key}/entities"].data)["entities"]}
    got = np.array([[s["pose"]["position"][k] for k in "xyz"] for s in ents["object/cup"]["spheres"]])
    assert np.allclose(got, pts + [0.5, 0.0, 1.0])      # the scene's points moved by the state's pose
    # the description is sent once per robot
    again = conv.convert(key, st, 6)
    assert not [o for o in again if o.topic.endswith("/robot_description")]


def test_constraint_points_per_type():
    from bikvil_proto.model import Constraint, make_geometry
    R, o = urdf.axis_angle([0, 0, 1], 0.5), np.array([1.0, 0.0, 0.0])

    def pts(ctype, geometry):
        return np.array(foxglove.constraint_points(Constraint(priority=0, keypoint=0, frame=0,
                                                              geometry=make_geometry(ctype, geometry)), R, o))
    assert np.allclose(pts("p2p", {"target": [0, 0, 0.1]}), [[1, 0, 0.1]])
    line = pts("p2l", {"point": [0, 0, 0], "direction": [0, 0, 2]})
    assert np.allclose(line, [[1, 0, -0.1], [1, 0, 0.1]])
    square = pts("p2P", {"point": [0, 0, 0], "normal": [0, 0, 1]})
    assert len(square) == 5 and np.allclose(square[0], square[-1]) and np.allclose(square[:, 2], 0)
