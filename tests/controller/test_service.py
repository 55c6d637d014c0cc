"""The controller service over a real router: commands, refusals, estop, watchdog, the state stream.

Every wait is on a condition (a state seen, a heartbeat heard, a queryable known); the watchdog's halt latency
and the state rate are figures of bench/bench_controller.py (``--service-seconds``), not asserted here."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

import handmade as hm
from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import Command, ControllerState, Heartbeat
from bikvil_proto.model import TaskModelUpdate
from bikvil_shared import topics
from helpers import wait_for, wait_queryable

ROBOT = "armar6t"


def _service(bus_env, robot, timeout):
    return subprocess.Popen([sys.executable, "-m", "bikvil_controller", "--robot", robot,
                             "--heartbeat-timeout", str(timeout)], env=bus_env)


@pytest.fixture
def service(bus_env):
    """A controller with a lenient watchdog (0.5 s), so scheduling gaps on a loaded CI machine do not halt it;
    the default 0.08 s timeout is tested in test_watchdog_halts_the_service_when_heartbeats_stop."""
    p = _service(bus_env, ROBOT, 0.5)
    yield p
    p.terminate()
    p.wait(10)


class Operator:
    """Sends commands, keeps a heartbeat, records the state stream."""

    def __init__(self, bus, robot=ROBOT, name="test"):
        self.bus = bus
        self.robot = robot
        self.name = name
        self.states: list[tuple[float, ControllerState]] = []
        self.beating = threading.Event()
        self.last_beat = 0.0
        self._stop = threading.Event()
        bus.subscribe(topics.CONTROLLER_STATE.key(robot=robot), lambda k, m: self.states.append((time.time(), m)),
                      ControllerState)
        self._hb = bus.publisher(topics.CONTROLLER_HEARTBEAT.key(robot=robot, operator=name), block=False)
        self._t = threading.Thread(target=self._beat, daemon=True)
        self._t.start()

    def _beat(self):
        while not self._stop.wait(0.02):    # the heartbeat's 50 Hz period (what is sent, not a synchronisation)
            if self.beating.is_set():
                self._hb.put(Heartbeat())
                self.last_beat = time.time()

    def cmd(self, op, **kw):
        return self.bus.request(topics.CONTROLLER_CMD.key(robot=self.robot, operator=self.name), Command(op=op, **kw),
                                timeout=10)

    def cmd_beating(self, op, tries=5, **kw):
        """A command that needs a fresh heartbeat: retried when a scheduling gap on a loaded machine made the
        controller see a stale one (the refusal itself is tested elsewhere)."""
        for _ in range(tries):
            r = self.cmd(op, **kw)
            if not (isinstance(r, ErrorReply) and r.code == "no_heartbeat"):
                return r
            time.sleep(0.05)   # retry interval: the next heartbeat is 20 ms away (not a synchronisation)
        return r

    def wait_state(self, pred, timeout=20.0):
        """The newest state once it satisfies ``pred``; AssertionError after ``timeout`` s."""
        if not wait_for(lambda: self.states and pred(self.states[-1][1]), timeout, interval=0.01):
            raise AssertionError(f"state not reached; last: {self.states[-1][1].state if self.states else None}")
        return self.states[-1][1]

    def next_states(self, n=10, timeout=20.0):
        """The newest state after ``n`` more have arrived (an observation window counted in states, not s)."""
        n0 = len(self.states)
        assert wait_for(lambda: len(self.states) >= n0 + n, timeout, interval=0.01), "the state stream stopped"
        return self.states[-1][1]

    def wait_heard(self, timeout=20.0):
        """Until the controller reports a heartbeat (the state's last_heartbeat): a beating command can go."""
        return self.wait_state(lambda s: s.last_heartbeat > 0, timeout)

    def close(self):
        self._stop.set()
        self._t.join(1)


def _operator(make_bus, robot=ROBOT):
    op = Operator(make_bus("operator"), robot)
    assert wait_for(lambda: op.states, 20), "no controller state received"
    return op


@pytest.fixture
def operator(service, make_bus):
    op = _operator(make_bus)
    yield op
    op.close()


def test_command_sequence_and_refusals(operator, make_bus):
    op = operator
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    r = op.cmd("start")
    assert isinstance(r, ErrorReply) and r.code == "no_model" and "idle" in r.message and "load" in r.message
    r = op.cmd("load")
    assert isinstance(r, ErrorReply) and "model or a task name" in r.message
    # load by task name: a learner stand-in answers bikvil/task/<task>/model
    lb = make_bus("learner")
    key = topics.TASK_MODEL.key(task="handmade_p2p")
    lb.queryable(key, lambda k, req: TaskModelUpdate(model=model, revision=1))
    assert wait_queryable(op.bus, str(key))   # the router knows the new queryable
    r = op.cmd("load", task="handmade_p2p")
    assert isinstance(r, Ack), r
    r = op.cmd("load", task="no_such_task")
    assert isinstance(r, ErrorReply) and "no_such_task" in r.message
    assert op.cmd("status").detail["state"] == "loaded"  # the failed load changed nothing
    bad = hm.scene_of(world)
    bad.objects = bad.objects[:1]
    r = op.cmd("set_scene", scene=bad)
    assert isinstance(r, ErrorReply) and "cube" in r.message
    assert isinstance(op.cmd("set_scene", scene=hm.scene_of(world)), Ack)
    r = op.cmd("start")
    assert isinstance(r, ErrorReply) and r.code == "no_heartbeat"
    op.beating.set()
    op.wait_heard()
    assert isinstance(op.cmd_beating("start"), Ack)
    assert isinstance(op.cmd("resume"), ErrorReply)
    op.wait_state(lambda s: s.state == "running" and s.phase.get("left") == "grasp")
    assert isinstance(op.cmd("pause"), Ack)
    st = op.wait_state(lambda s: s.state == "paused" and all(v == 0.0 for v in s.dq))   # braked to a stop
    assert op.next_states().q == pytest.approx(st.q, abs=1e-9)  # paused: not moving
    assert isinstance(op.cmd_beating("resume"), Ack)
    st = op.wait_state(lambda s: s.state in ("done", "failed") or "watchdog" in s.message, timeout=40)
    assert st.state == "done", st.message
    assert st.progress == pytest.approx(1.0)
    assert st.errors == {} or all(v < 0.05 for v in st.errors.values())
    r = op.cmd("pause")
    assert isinstance(r, ErrorReply) and "done" in r.message


def test_bad_payloads(operator):
    key = topics.CONTROLLER_CMD.key(robot=ROBOT, operator="test")
    r = operator.bus.request(key, b"\x93\x01\x02", timeout=10)
    assert isinstance(r, ErrorReply) and r.code == "bad_request"
    r = operator.bus.request(key, Heartbeat(), timeout=10)
    assert isinstance(r, ErrorReply)
    import msgspec
    raw = msgspec.msgpack.encode({"type": "controller.command.v2", "op": "fly"})
    r = operator.bus.request(key, raw, timeout=10)
    assert isinstance(r, ErrorReply) and "op" in r.message
    # v1 carried the operator as free text: refused (the operator comes from the key only)
    raw = msgspec.msgpack.encode({"type": "controller.command.v1", "op": "estop", "operator": "mallory"})
    r = operator.bus.request(key, raw, timeout=10)
    assert isinstance(r, ErrorReply) and r.code == "bad_request" and "controller.command.v1" in r.message


def _start(op):
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    op.beating.set()
    assert isinstance(op.cmd("load", model=model), Ack)
    assert isinstance(op.cmd("set_scene", scene=hm.scene_of(world)), Ack)
    op.wait_heard()
    assert isinstance(op.cmd_beating("start"), Ack)
    op.wait_state(lambda s: s.state == "running" and any(abs(v) > 1e-3 for v in s.dq))


def test_estop_halts_is_latched_and_operators_come_from_the_key(operator, make_bus):
    _start(operator)
    st = operator.wait_state(lambda s: s.state == "running")
    assert st.operator == "test"                       # the operator of the key that started it
    r = operator.cmd("estop")
    assert isinstance(r, Ack) and "by test" in r.message
    st = operator.wait_state(lambda s: s.state == "estopped" and all(v == 0.0 for v in s.dq))  # braked to a stop
    assert operator.next_states().q == pytest.approx(st.q, abs=1e-12)
    r = operator.cmd("start")
    assert isinstance(r, ErrorReply) and r.code == "estopped"
    other = Operator(operator.bus, ROBOT, name="bob")   # a second operator resets: its name is in the reply
    try:
        r = other.cmd("reset")
        assert isinstance(r, Ack) and "by bob" in r.message
    finally:
        other.close()


def test_watchdog_halts_the_service_when_heartbeats_stop(bus_env, make_bus):
    """The default 0.08 s timeout over the bus: halted by the watchdog, braked to a stop, no resume without a
    heartbeat. That it halts on the next cycle is test_runner's (a test clock); how soon over the bus on this
    machine is bench_controller's watchdog figure."""
    p = _service(bus_env, ROBOT + "w", 0.08)
    try:
        operator = _operator(make_bus, ROBOT + "w")
        _watchdog(operator)
        operator.close()
    finally:
        p.terminate()
        p.wait(10)


def _watchdog(operator):
    _start(operator)
    operator.beating.clear()
    st = operator.wait_state(lambda s: s.halted_at > 0)
    assert st.state == "paused" and "watchdog" in st.message
    st = operator.wait_state(lambda s: all(v == 0.0 for v in s.dq))   # braked to a stop
    assert st.state == "paused" and operator.next_states().q == pytest.approx(st.q, abs=1e-12)
    assert isinstance(operator.cmd("resume"), ErrorReply)  # no heartbeat, no resume


def test_state_stream(operator):
    """States keep coming and carry the robot (the rate is bench_controller's ``service_state_rate``)."""
    st = operator.next_states(20)
    assert len(st.q) == 17 and st.joint_names[0] == "torso" and set(st.tcp) == {"left", "right"}
    stamps = [m.header.stamp for _, m in operator.states[-21:]]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]              # in order, time moving on


def test_bad_arguments_are_refused(bus_env):
    for args, what in ((["--robot", "no/slash"], "robot name"), (["--heartbeat-timeout", "0"], "must be > 0"),
                       (["--plant", "rocket"], "invalid choice")):
        r = subprocess.run([sys.executable, "-m", "bikvil_controller", *args], env=bus_env, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and what in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_loop_timing_settings_out_of_range_are_refused():
    from bikvil_controller.settings import ControllerSettings

    assert ControllerSettings.load({"BIKVIL_CONTROLLER_SPIN_BEFORE_DEADLINE": "0"}).service.spin_before_deadline == 0
    for key, bad, what in (("SPIN_BEFORE_DEADLINE", "-0.001", "at least 0 and below the control period"),
                           ("SPIN_BEFORE_DEADLINE", "0.5", "at least 0 and below the control period"),
                           ("SWITCH_INTERVAL", "0", "above 0")):
        with pytest.raises(ValueError, match=f"BIKVIL_CONTROLLER_{key} must be {what}"):
            ControllerSettings.load({f"BIKVIL_CONTROLLER_{key}": bad})
