"""The run-state machine without the bus (deterministic clock): transitions, refusals, watchdog, estop."""
import numpy as np
import pytest

import handmade as hm
from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import Command
from bikvil_controller.plants import KinematicPlant
from bikvil_controller.robot import Robot
from bikvil_controller.runner import ALLOWED, Runner, RunnerSettings


class Clock:
    t = 1000.0

    def __call__(self):
        return self.t


@pytest.fixture(scope="module")
def robot():
    return Robot()


def make(robot, plant=None):
    clock = Clock()
    plant = plant or KinematicPlant(robot.lower, robot.upper)
    return Runner("r", robot, plant, RunnerSettings(), clock=clock), clock


def ready(run, clock):
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    assert isinstance(run.handle(Command(op="load", model=model)), Ack)
    assert isinstance(run.handle(Command(op="set_scene", scene=hm.scene_of(world))), Ack)
    run.heartbeat()


def test_every_state_refuses_what_does_not_fit(robot):
    run, clock = make(robot)
    for op in ("set_scene", "start", "pause", "resume", "stop"):
        r = run.handle(Command(op=op))
        assert isinstance(r, ErrorReply) and r.code == "wrong_state" and "'idle'" in r.message
    assert run.state == "idle"
    assert isinstance(run.handle(None), ErrorReply)
    assert set(ALLOWED) == {"idle", "loaded", "ready", "running", "paused", "done", "stopped", "failed", "estopped"}


def test_watchdog_halts_on_the_next_cycle(robot):
    run, clock = make(robot)
    ready(run, clock)
    assert isinstance(run.handle(Command(op="start")), Ack)
    for _ in range(30):
        clock.t += 0.01
        run.heartbeat()
        run.tick()
    assert run.state == "running"
    q_before, _ = run.plant.read()
    clock.t += 0.081  # heartbeat now older than the 0.08 s timeout
    run.tick()
    assert run.state == "paused" and "watchdog" in run.message
    assert run.halted_at - run.last_heartbeat < 0.1
    q_after, dq = run.plant.read()
    assert np.all(dq == 0) and np.allclose(q_before, q_after)
    r = run.handle(Command(op="resume"))
    assert isinstance(r, ErrorReply) and r.code == "no_heartbeat"
    run.heartbeat()
    assert isinstance(run.handle(Command(op="resume")), Ack) and run.state == "running"


@pytest.mark.parametrize("stage", ["idle", "loaded", "ready", "running", "paused"])
def test_estop_from_anywhere(robot, stage):
    run, clock = make(robot)
    if stage != "idle":
        model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
        run.handle(Command(op="load", model=model))
        if stage != "loaded":
            run.handle(Command(op="set_scene", scene=hm.scene_of(world)))
            run.heartbeat()
            if stage in ("running", "paused"):
                run.handle(Command(op="start"))
                for _ in range(20):
                    clock.t += 0.01
                    run.heartbeat()
                    run.tick()
                if stage == "paused":
                    run.handle(Command(op="pause"))
    assert run.state == stage
    assert isinstance(run.handle(Command(op="estop", operator="me")), Ack)
    assert run.state == "estopped" and np.all(run.plant.read()[1] == 0) and "me" in run.message
    q0, _ = run.plant.read()
    run.tick()
    assert np.allclose(run.plant.read()[0], q0)  # nothing moves after an estop


def test_runner_with_mujoco_plant(robot):
    from bikvil_controller.mujoco_plant import MujocoPlant
    run, clock = make(robot, MujocoPlant(robot))
    ready(run, clock)
    assert isinstance(run.handle(Command(op="start")), Ack)
    assert "cube" in run.plant.objects  # the scene was built into the simulation
    for _ in range(1500):
        clock.t += 0.01
        run.heartbeat()
        run.tick()
        if run.state != "running":
            break
    assert run.state == "done", run.message
    st = run.snapshot()
    assert st.plant == "mujoco" and st.progress == pytest.approx(1.0) and len(st.q) == 17
