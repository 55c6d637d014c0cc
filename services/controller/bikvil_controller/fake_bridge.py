"""A fake robot bridge for tests and demos: ``python -m bikvil_controller.fake_bridge --robot NAME``.

Subscribes to JointTargets, moves each joint towards its target (first-order lag ``--lag`` s, zero velocity
on ``halt``), and publishes JointStates at ``--rate`` Hz — what an ArmarX or ROS 2 bridge does with real
joint controllers.
"""
from __future__ import annotations

import argparse
import threading
import time

import numpy as np

from bikvil_proto.controller import JointStates, JointTargets
from bikvil_shared import topics
from bikvil_shared.service import run

from .robot import HOME_Q, JOINT_NAMES


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="fake_bridge")
    ap.add_argument("--robot", default="armar6")
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--lag", type=float, default=0.02, help="joint position lag time constant (s)")
    a = ap.parse_args(argv)
    topics.check_name("robot", a.robot)

    def start(bus):
        lock = threading.Lock()
        st = {"q": HOME_Q.copy(), "target": HOME_Q.copy(), "dq": np.zeros(len(HOME_Q)), "hands": {}}
        stop = threading.Event()

        def on_targets(key, m: JointTargets):
            if tuple(m.joint_names) != JOINT_NAMES or len(m.q) != len(JOINT_NAMES) or not np.isfinite(m.q).all():
                return  # another joint order, or a non-finite target: a real bridge ignores it too
            with lock:
                st["target"] = np.asarray(m.q, float)
                st["hands"] = dict(m.hands_closed)
                if m.halt:
                    st["target"] = st["q"].copy()

        bus.subscribe(topics.ROBOT_JOINT_TARGETS.key(robot=a.robot), on_targets)
        pub = bus.publisher(topics.ROBOT_JOINT_STATES.key(robot=a.robot), block=False)

        def loop():
            dt = 1.0 / a.rate
            while not stop.is_set():
                with lock:
                    q_new = st["q"] + (st["target"] - st["q"]) * min(1.0, dt / a.lag)
                    st["dq"], st["q"] = (q_new - st["q"]) / dt, q_new
                    msg = JointStates(joint_names=list(JOINT_NAMES), q=st["q"].tolist(), dq=st["dq"].tolist(),
                                      hands_closed=st["hands"])
                pub.put(msg)
                time.sleep(dt)

        t = threading.Thread(target=loop, daemon=True)
        t.start()

        def stopper():
            stop.set()
            t.join(1)
        return stopper

    return run("fake_bridge", start)


if __name__ == "__main__":
    raise SystemExit(main())
