"""The ARMAR-6 model: sanitised URDF, joints, limits, TCP frames."""
import numpy as np
import pinocchio as pin
import pytest

from bikvil_controller.robot import ARM_JOINTS, JOINT_NAMES, Robot, sanitise_urdf, urdf_path


@pytest.fixture(scope="module")
def robot():
    return Robot()


def test_raw_urdf_has_the_known_defects():
    raw = urdf_path().read_text()
    assert 'rpy="1.5707963, 1.3089969' in raw and raw.count('type="continuous"') == 6
    fixed = sanitise_urdf(raw)
    assert "," not in "".join(s.split('"')[1] for s in fixed.split("rpy=")[1:])
    assert 'type="continuous"' not in fixed


def test_joints_and_limits(robot):
    assert robot.model.nq == robot.model.nv == 17
    assert JOINT_NAMES[0] == "torso" and JOINT_NAMES[1:9] == tuple(f"left_{j}" for j in ARM_JOINTS)
    lim = {d["name"]: d for d in robot.describe()}
    assert lim["torso"]["lower"] == pytest.approx(-0.365) and lim["torso"]["upper"] == 0.0
    for side in ("left", "right"):
        assert lim[f"{side}_Cla1"]["upper"] == pytest.approx(1.3962634016)
        assert lim[f"{side}_Elb1"]["lower"] == 0.0 and lim[f"{side}_Elb1"]["upper"] == pytest.approx(2.51)
        for j in ("Sho1", "Sho3", "Elb2"):  # unlimited in the robot: wide limits
            assert lim[f"{side}_{j}"]["upper"] == pytest.approx(2 * np.pi, abs=1e-5)
    assert robot.within_limits(robot.home)


def test_geometry_matches_the_robot(robot):
    """Shoulders about 1.37 m high and 0.76 m apart; left arm on +y (x forward)."""
    pin.framesForwardKinematics(robot.model, robot.data, np.zeros(17))
    sh = {s: robot.data.oMf[robot.model.getFrameId(f"arm_t23_{r}")].translation for s, r in (("left", "r0"), ("right", "r1"))}
    assert sh["left"][2] == pytest.approx(1.37, abs=0.02)
    assert np.linalg.norm(sh["left"] - sh["right"]) == pytest.approx(0.76, abs=0.01)
    assert sh["left"][1] > 0 > sh["right"][1]
    T = robot.fk(robot.home)
    assert T["left"][:3, 3] == pytest.approx([0.45, 0.22, 1.0], abs=0.01)
    assert T["right"][:3, 3] == pytest.approx([0.45, -0.22, 1.0], abs=0.01)


def test_tcp_jacobian_matches_finite_differences(robot):
    q = robot.home.copy()
    robot.update(q)
    J = robot.tcp_jacobian("left")[:3]
    p0 = robot.fk(q)["left"][:3, 3]
    for i in (0, 2, 5):
        dq = np.zeros(17)
        dq[i] = 1e-6
        assert (robot.fk(q + dq)["left"][:3, 3] - p0) / 1e-6 == pytest.approx(J[:, i], abs=1e-4)
