"""The real-robot path: the controller service with the bridge plant against a fake bridge process."""
import subprocess
import sys

import numpy as np
import pytest

import handmade as hm
from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import JointStates
from bikvil_shared import topics
from helpers import wait_for, wait_subscribed
from test_service import Operator

ROBOT = "armar6b"


@pytest.fixture
def controller(bus_env):
    # lenient timeouts for a loaded CI machine (test_service checks the default 0.08 s watchdog)
    p = subprocess.Popen([sys.executable, "-m", "bikvil_controller", "--robot", ROBOT, "--plant", "bridge",
                          "--heartbeat-timeout", "0.5", "--bridge-timeout", "1.0"], env=bus_env)
    yield p
    p.terminate()
    p.wait(10)


def test_bridge_plant_with_fake_bridge(controller, bus_env, make_bus):
    op = Operator(make_bus("operator"), ROBOT)
    assert wait_for(lambda: op.states, 20), "no controller state received"
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    op.beating.set()
    assert isinstance(op.cmd("load", model=model), Ack)
    assert isinstance(op.cmd("set_scene", scene=hm.scene_of(world)), Ack)
    r = op.cmd_beating("start")
    assert isinstance(r, ErrorReply) and r.code == "plant_not_ready" and "joint_states" in r.message
    states = []
    probe = make_bus("probe")
    probe.subscribe(topics.ROBOT_JOINT_STATES.key(robot=ROBOT), lambda k, m: states.append(m), JointStates)
    bridge = subprocess.Popen([sys.executable, "-m", "bikvil_controller.fake_bridge", "--robot", ROBOT], env=bus_env)
    try:
        assert wait_for(lambda: states, 30), "the fake bridge publishes no joint states"

        def started() -> bool:   # the controller's plant is ready once it has heard the bridge
            nonlocal r
            r = op.cmd_beating("start")
            return isinstance(r, Ack)
        assert wait_for(started, 20, interval=0.1), r
        st = op.wait_state(lambda s: s.state in ("done", "failed") or "watchdog" in s.message, timeout=60)
        assert st.state == "done", st.message
        q0, q1 = np.array(states[0].q), np.array(states[-1].q)
        assert np.abs(q1 - q0).max() > 0.1          # the bridge's robot moved
        assert st.q == pytest.approx(states[-1].q, abs=0.05)  # and the controller reports the bridge's joints
        # a running controller whose bridge goes silent halts and says why
        assert isinstance(op.cmd("load", model=model), Ack)
        assert isinstance(op.cmd("set_scene", scene=hm.scene_of(world)), Ack)
        assert isinstance(op.cmd_beating("start"), Ack)
        op.wait_state(lambda s: s.state == "running")
        bridge.terminate()
        bridge.wait(10)
        st = op.wait_state(lambda s: s.state != "running", timeout=10)
        assert st.state == "failed" and ("old" in st.message or "no joint states" in st.message) \
            and st.halted_at > 0
    finally:
        if bridge.poll() is None:
            bridge.terminate()
            bridge.wait(10)
        op.close()


def test_bridge_plant_never_publishes_non_finite_or_out_of_limit_targets(make_bus):
    from bikvil_controller.bridge import BridgePlant
    from bikvil_controller.robot import HOME_Q, JOINT_NAMES, NQ, Robot
    from bikvil_proto.controller import JointTargets

    robot, name = Robot(), "armar6n"
    got: list[JointTargets] = []
    probe = make_bus("probe")
    probe.subscribe(topics.ROBOT_JOINT_TARGETS.key(robot=name), lambda k, m: got.append(m), JointTargets)
    ctrl = make_bus("controller")
    plant = BridgePlant(ctrl, name, limits=(robot.lower, robot.upper))
    states = probe.publisher(topics.ROBOT_JOINT_STATES.key(robot=name))
    assert wait_subscribed(probe, str(topics.ROBOT_JOINT_STATES.key(robot=name)))     # the plant hears the probe
    assert wait_subscribed(ctrl, str(topics.ROBOT_JOINT_TARGETS.key(robot=name)))     # and the probe the plant
    states.put(JointStates(joint_names=list(JOINT_NAMES), q=HOME_Q.tolist(), dq=[0.0] * NQ))
    assert wait_for(lambda: plant.stamp != 0.0, 20), "the plant heard no joint states"
    plant.command(np.full(NQ, 0.1), 0.01, {})                 # a good target
    broken = HOME_Q.copy()
    broken[4] = np.nan
    states.put(JointStates(joint_names=list(JOINT_NAMES), q=broken.tolist(), dq=[0.0] * NQ))
    assert wait_for(lambda: np.isnan(plant.read()[0][4]), 20), "the plant did not read the NaN measurement"
    plant.command(np.full(NQ, np.nan), 0.01, {})              # NaN command → a hold of the last good target
    plant.command(np.full(NQ, 100.0), 1.0, {})                # absurd command → clipped to the joint limits
    plant.halt()                                              # NaN measurement → hold of the last good target
    assert wait_for(lambda: len(got) >= 4, 20)
    assert len(got) == 4 and plant.refused == 1
    for m in got:
        q = np.asarray(m.q)
        assert np.isfinite(q).all() and np.isfinite(m.dq).all()
        assert np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12)
    assert got[1].halt and got[3].halt and np.asarray(got[2].q) == pytest.approx(np.clip(
        np.asarray(got[1].q) + 100.0, robot.lower, robot.upper))
