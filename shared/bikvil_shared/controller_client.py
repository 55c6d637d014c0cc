"""Remote operation of the Bi-KAC controller over the bus: the one client of ``bikvil control`` and the main job.

Commands are acknowledged queries on ``bikvil/controller/<robot>/cmd/<operator>`` (the operator name is part of
the key; on a secured bus the router ties it to the certificate's common name). While a run is active a thread
publishes a heartbeat on ``…/heartbeat/<operator>`` every ``heartbeat_period_s`` (the controller halts the arms
when it stops), and the state stream ``…/state`` is watched until the run ends.
"""
from __future__ import annotations

import contextlib
import threading
import time
from typing import Callable, Iterator, Optional

from bikvil_proto import Ack, ErrorReply
from bikvil_proto.controller import Command, ControllerState, Heartbeat, Scene
from bikvil_proto.model import TaskModel

from . import topics

#: run states after which a run is over (the controller needs a new command to move again)
TERMINAL = ("done", "failed", "stopped", "estopped")


class ControllerRefused(RuntimeError):
    """The controller answered a command with an ErrorReply (``code``: its machine-readable reason)."""

    def __init__(self, op: str, code: str, message: str):
        super().__init__(f"controller refused {op} ({code}): {message}")
        self.op, self.code, self.message = op, code, message


class ControllerClient:
    """Commands, heartbeat and state stream of one robot's controller, as operator ``operator``.

    ``states`` holds every ControllerState received (in order); ``last`` the newest or None; ``run_states``
    the states of the last :meth:`run`, from its command to the state it returned.
    """

    def __init__(self, bus, robot: str = "armar6", operator: str = "operator", heartbeat_period_s: float = 0.02):
        self.bus = bus
        self.robot = topics.check_name("robot", robot)
        self.operator = topics.check_name("operator", operator)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.states: list[ControllerState] = []
        self.run_states: list[ControllerState] = []
        self._new = threading.Condition()
        self._cmd_key = topics.CONTROLLER_CMD.key(robot=self.robot, operator=self.operator)
        self._hb = bus.publisher(topics.CONTROLLER_HEARTBEAT.key(robot=self.robot, operator=self.operator),
                                 block=False)
        bus.subscribe(topics.CONTROLLER_STATE.key(robot=self.robot), self._on_state, ControllerState)

    def _on_state(self, _key: str, st: ControllerState) -> None:
        with self._new:
            self.states.append(st)
            self._new.notify_all()

    @property
    def last(self) -> Optional[ControllerState]:
        return self.states[-1] if self.states else None

    # -- commands ---------------------------------------------------------------------------------------------
    def command(self, op: str, timeout: float = 10.0, **kw) -> Ack:
        """Send ``Command(op, **kw)`` and return its Ack; ControllerRefused on an ErrorReply, TimeoutError when
        nobody answers within ``timeout`` s. A fresh session may not know the route to the controller yet: an
        immediate "no reply" (nobody reached, nothing executed) is retried until ``timeout``."""
        cmd = Command(op=op, **kw)
        end = time.monotonic() + timeout
        while True:
            t0 = time.monotonic()
            try:
                r = self.bus.request(self._cmd_key, cmd, timeout=max(0.5, end - t0))
                break
            except (TimeoutError, RuntimeError) as e:
                if time.monotonic() - t0 < 0.5 and time.monotonic() < end:
                    time.sleep(0.1)
                    continue
                raise TimeoutError(f"the controller of {self.robot} did not answer {op}: {e}") from None
        if isinstance(r, ErrorReply):
            raise ControllerRefused(op, r.code, r.message)
        return r

    def load(self, task: str = "", model: Optional[TaskModel] = None) -> Ack:
        """Load ``model``, or the task model the learner publishes for ``task``."""
        return self.command("load", task=task, model=model, timeout=30.0)

    def set_scene(self, scene: Scene) -> Ack:
        return self.command("set_scene", scene=scene, timeout=30.0)

    def pause(self) -> Ack:
        return self.command("pause")

    def stop(self) -> Ack:
        return self.command("stop")

    def estop(self) -> Ack:
        return self.command("estop")

    def reset(self) -> Ack:
        return self.command("reset")

    def status(self) -> Ack:
        return self.command("status")

    # -- runs -------------------------------------------------------------------------------------------------
    @contextlib.contextmanager
    def heartbeat(self) -> Iterator[None]:
        """Publish heartbeats while the block runs."""
        stop = threading.Event()

        def beat() -> None:
            while not stop.is_set():
                self._hb.put(Heartbeat())
                stop.wait(self.heartbeat_period_s)

        t = threading.Thread(target=beat, name="controller-heartbeat", daemon=True)
        t.start()
        try:
            yield
        finally:
            stop.set()
            t.join(1.0)

    def _command_beating(self, op: str, tries: int = 50) -> Ack:
        """``op`` needs a fresh heartbeat: retried while the controller has not seen one yet (no_heartbeat)."""
        for i in range(tries):
            try:
                return self.command(op)
            except ControllerRefused as e:
                if e.code != "no_heartbeat" or i == tries - 1:
                    raise
                time.sleep(self.heartbeat_period_s * 2)
        raise AssertionError("unreachable")

    def run(self, op: str = "start", timeout: float = 120.0, until: tuple[str, ...] = TERMINAL,
            on_ack: Callable[[Ack], None] | None = None,
            on_state: Callable[[ControllerState], None] | None = None) -> ControllerState:
        """``start`` (or ``resume``) a run with the heartbeat going and watch the state stream until the state is
        one of ``until`` (or it leaves ``running`` once it was seen running); return that state.

        A state from before the command may still arrive, so a non-running state counts only once the run was
        seen running, or when it is in ``until`` and arrived after the first second. TimeoutError after ``timeout``
        s."""
        with self.heartbeat():
            n0 = len(self.states)
            ack = self._command_beating(op)
            if on_ack is not None:
                on_ack(ack)
            t_ack = time.monotonic()
            end = t_ack + timeout
            seen_running = False
            i = n0
            while True:
                with self._new:
                    while i >= len(self.states):
                        left = end - time.monotonic()
                        if left <= 0:
                            raise TimeoutError(f"the controller did not finish {op} within {timeout:.0f} s")
                        self._new.wait(min(left, 0.2))
                    batch = self.states[i:]
                    i = len(self.states)
                for k, st in enumerate(batch):
                    if on_state is not None:
                        on_state(st)
                    seen_running |= st.state == "running"
                    if st.state != "running" and (
                            seen_running or (st.state in until and time.monotonic() - t_ack > 1.0)):
                        self.run_states = self.states[n0:i - len(batch) + k + 1]
                        return st
