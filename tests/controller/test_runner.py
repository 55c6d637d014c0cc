"""The run-state machine without the bus (deterministic clock): transitions, refusals, watchdog, estop latch,
braking within the acceleration limits, operators, per-cycle checks, input validation."""
import msgspec
import numpy as np
import pytest

import handmade as hm
from bikvil_proto import Ack, ErrorReply, NDArray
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


def ready(run, clock, operator="alice"):
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    assert isinstance(run.handle(Command(op="load", model=model), operator), Ack)
    assert isinstance(run.handle(Command(op="set_scene", scene=hm.scene_of(world)), operator), Ack)
    run.heartbeat(operator)


def running(run, clock, cycles=30, operator="alice"):
    ready(run, clock, operator)
    assert isinstance(run.handle(Command(op="start"), operator), Ack)
    for _ in range(cycles):
        clock.t += 0.01
        run.heartbeat(operator)
        run.tick()
    assert run.state == "running"


def brake_watch(run, clock, cycles=100):
    """Tick ``cycles`` periods and return the commanded velocities (the plant's) of every cycle."""
    vs = [run.plant.read()[1]]
    for _ in range(cycles):
        clock.t += 0.01
        run.tick()
        vs.append(run.plant.read()[1])
    return np.array(vs)


def test_every_state_refuses_what_does_not_fit(robot):
    run, clock = make(robot)
    for op in ("set_scene", "pause", "resume", "stop", "reset"):
        r = run.handle(Command(op=op))
        assert isinstance(r, ErrorReply) and r.code == "wrong_state" and "'idle'" in r.message
    assert run.state == "idle"
    assert isinstance(run.handle(None), ErrorReply)
    assert set(ALLOWED) == {"idle", "loaded", "ready", "running", "paused", "done", "stopped", "failed", "estopped"}


def test_start_without_model_scene_or_heartbeat_says_why(robot):
    run, clock = make(robot)
    r = run.handle(Command(op="start"), "alice")
    assert r.code == "no_model" and "load" in r.message
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    run.handle(Command(op="load", model=model), "alice")
    r = run.handle(Command(op="start"), "alice")
    assert r.code == "no_scene" and "set_scene" in r.message and "handmade_p2p" in r.message
    run.handle(Command(op="set_scene", scene=hm.scene_of(world)), "alice")
    r = run.handle(Command(op="start"), "alice")
    assert r.code == "no_heartbeat" and "alice" in r.message and "heartbeat/alice" in r.message
    run.heartbeat("bob")           # somebody else's heartbeat does not count for alice
    r = run.handle(Command(op="start"), "alice")
    assert r.code == "no_heartbeat" and run.state == "ready"


def test_watchdog_halts_on_the_next_cycle_and_brakes_within_limits(robot):
    run, clock = make(robot)
    running(run, clock)
    clock.t += 0.081  # heartbeat now older than the 0.08 s timeout
    run.tick()
    assert run.state == "paused" and "watchdog" in run.message and "alice" in run.message
    assert run.halted_at - run.last_heartbeat < 0.1
    vs = brake_watch(run, clock)
    acc = np.abs(np.diff(vs, axis=0)) / 0.01
    assert acc.max() <= robot.amax.max() * (1 + 1e-9)           # the halt decelerates within the limits
    assert np.all(vs[-1] == 0) and not run.braking
    q_after, _ = run.plant.read()
    brake_watch(run, clock, 5)
    assert np.allclose(run.plant.read()[0], q_after)             # and then holds
    r = run.handle(Command(op="resume"), "alice")
    assert isinstance(r, ErrorReply) and r.code == "no_heartbeat"
    run.heartbeat("alice")
    assert isinstance(run.handle(Command(op="resume"), "alice"), Ack) and run.state == "running"


def test_only_the_runs_operator_keeps_it_alive_and_resumes_it(robot):
    run, clock = make(robot)
    running(run, clock, operator="alice")
    for _ in range(10):                 # bob's heartbeats do not keep alice's run alive
        clock.t += 0.01
        run.heartbeat("bob")
        run.tick()
    assert run.state == "paused" and "'alice'" in run.message
    run.heartbeat("bob")
    r = run.handle(Command(op="resume"), "bob")
    assert r.code == "not_owner" and "alice" in r.message
    run.heartbeat("alice")
    assert isinstance(run.handle(Command(op="resume"), "alice"), Ack)
    assert isinstance(run.handle(Command(op="stop"), "bob"), Ack)   # stopping is open to every operator
    assert "bob" in run.message


def test_the_clock_is_monotonic_by_default(robot):
    import time
    run = Runner("r", robot, KinematicPlant(robot.lower, robot.upper))
    assert run.clock is time.monotonic


@pytest.mark.parametrize("stage", ["idle", "loaded", "ready", "running", "paused"])
def test_estop_from_anywhere_is_latched_until_reset(robot, stage):
    run, clock = make(robot)
    if stage != "idle":
        model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
        run.handle(Command(op="load", model=model), "alice")
        if stage != "loaded":
            run.handle(Command(op="set_scene", scene=hm.scene_of(world)), "alice")
            run.heartbeat("alice")
            if stage in ("running", "paused"):
                run.handle(Command(op="start"), "alice")
                for _ in range(20):
                    clock.t += 0.01
                    run.heartbeat("alice")
                    run.tick()
                if stage == "paused":
                    run.handle(Command(op="pause"), "alice")
    assert run.state == stage
    assert isinstance(run.handle(Command(op="estop"), "me"), Ack)
    assert run.state == "estopped" and "me" in run.message
    if run.braking:
        r = run.handle(Command(op="reset"), "me")
        assert r.code == "braking"
    vs = brake_watch(run, clock)
    assert np.abs(np.diff(vs, axis=0)).max() / 0.01 <= robot.amax.max() * (1 + 1e-9)
    q0, _ = run.plant.read()
    run.tick()
    assert np.allclose(run.plant.read()[0], q0) and np.all(run.plant.read()[1] == 0)  # nothing moves
    if stage != "idle":   # latched: a new scene and start (with a heartbeat) do not run the arms again
        model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
        for op, kw in (("set_scene", {"scene": hm.scene_of(world)}), ("start", {}), ("load", {"model": model})):
            run.heartbeat("alice")
            r = run.handle(Command(op=op, **kw), "alice")
            assert isinstance(r, ErrorReply) and r.code == "estopped" and "reset" in r.message
        assert run.state == "estopped"
    r = run.handle(Command(op="reset"), "me")
    assert isinstance(r, Ack) and run.state == ("idle" if stage == "idle" else "loaded") and "me" in r.message
    if stage != "idle":
        ready(run, clock)
        assert isinstance(run.handle(Command(op="start"), "alice"), Ack)


class NaNPlant(KinematicPlant):
    """Reports NaN joints after ``after`` commands (a broken encoder)."""

    after = 10

    def read(self):
        q, dq = super().read()
        if self.t > self.after * 0.01:
            q[3] = np.nan
        return q, dq


def test_non_finite_measurement_halts_and_fails_with_the_reason(robot):
    plant = NaNPlant(robot.lower, robot.upper)
    sent = []
    orig = plant.command
    plant.command = lambda dq, *a, **k: (sent.append(np.asarray(dq)), orig(dq, *a, **k))
    run, clock = make(robot, plant)
    ready(run, clock)
    run.handle(Command(op="start"), "alice")
    for _ in range(40):
        clock.t += 0.01
        run.heartbeat("alice")
        run.tick()
    assert run.state == "failed" and "not finite" in run.message and "left_Sho2" in run.message
    assert all(np.isfinite(v).all() for v in sent)


def _with_nan_vmp_weight(model):
    d = msgspec.to_builtins(model)
    c = d["edges"][1]["constraints"][0]
    w = np.zeros((20, 3))
    w[5, 1] = np.nan
    c["vmp"]["weights"] = msgspec.to_builtins(NDArray.from_numpy(w))
    return msgspec.convert(d, type(model))


def test_load_and_set_scene_refuse_non_finite_and_absurd_input_naming_the_field(robot):
    run, clock = make(robot)
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    r = run.handle(Command(op="load", model=_with_nan_vmp_weight(model)))
    assert r.code == "bad_model" and "vmp.weights[5, 1] is nan" in r.message and run.state == "idle"
    assert isinstance(run.handle(Command(op="load", model=model)), Ack)
    for change, what in ((lambda o: setattr(o, "grasp_point", [0.0, float("inf"), 0.0]), "grasp_point[1] is inf"),
                         (lambda o: setattr(o, "scale", float("nan")), "scale is nan"),
                         (lambda o: setattr(o, "scale", 50.0), "scale must be"),
                         (lambda o: o.pose.__setitem__(3, 1000.0), "outside the workspace"),
                         (lambda o: setattr(o, "points", NDArray.from_numpy(o.points.to_numpy() * 1e5)),
                          "outside the workspace")):
        sc = hm.scene_of(world)
        change(sc.objects[1])
        r = run.handle(Command(op="set_scene", scene=sc))
        assert isinstance(r, ErrorReply) and r.code == "bad_scene" and what in r.message, r.message
        assert "objects[1]" in r.message and run.state == "loaded"


def test_runner_with_mujoco_plant(robot):
    from bikvil_controller.mujoco_plant import MujocoPlant
    run, clock = make(robot, MujocoPlant(robot))
    ready(run, clock)
    assert isinstance(run.handle(Command(op="start"), "alice"), Ack)
    assert "cube" in run.plant.objects  # the scene was built into the simulation
    for _ in range(1500):
        clock.t += 0.01
        run.heartbeat("alice")
        run.tick()
        if run.state != "running":
            break
    assert run.state == "done", run.message
    st = run.snapshot()
    assert st.plant == "mujoco" and st.progress == pytest.approx(1.0) and len(st.q) == 17 and st.operator == "alice"
