"""``python -m bikvil_controller --robot armar6 [--plant kinematic|mujoco|bridge] [--heartbeat-timeout S]
[--bridge-timeout S] [--no-watchdog] [--state-rate HZ]``"""
from __future__ import annotations

import argparse
import os
import sys

from bikvil_shared import topics
from bikvil_shared.service import run

from .runner import RunnerSettings
from .service import ControllerService, ServiceSettings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bikvil_controller", description="Bi-KAC controller service")
    ap.add_argument("--robot", default="armar6", help="robot name in the key expressions")
    ap.add_argument("--plant", default=os.environ.get("BIKVIL_PLANT", "kinematic"), choices=["kinematic", "mujoco", "bridge"])
    ap.add_argument("--heartbeat-timeout", type=float,
                    default=float(os.environ.get("BIKVIL_HEARTBEAT_TIMEOUT", RunnerSettings.heartbeat_timeout)),
                    help="halt when the operator's heartbeat is older than this (s)")
    ap.add_argument("--no-watchdog", action="store_true", help="run without an operator heartbeat")
    ap.add_argument("--bridge-timeout", type=float, default=ServiceSettings.bridge_timeout,
                    help="bridge plant: halt when joint states are older than this (s)")
    ap.add_argument("--state-rate", type=float, default=ServiceSettings.state_rate, help="state stream rate (Hz)")
    a = ap.parse_args(argv)
    if a.heartbeat_timeout <= 0 or a.state_rate <= 0 or a.bridge_timeout <= 0:
        ap.error("--heartbeat-timeout, --bridge-timeout and --state-rate must be > 0")
    try:
        topics.check_name("robot", a.robot)
    except ValueError as e:
        ap.error(str(e))
    rs = RunnerSettings(heartbeat_timeout=a.heartbeat_timeout, watchdog=not a.no_watchdog)
    ss = ServiceSettings(robot=a.robot, plant=a.plant, state_rate=a.state_rate, bridge_timeout=a.bridge_timeout)

    def start(bus):
        svc = ControllerService(bus, ss, rs)
        return svc.stop

    return run("controller", start)


if __name__ == "__main__":
    sys.exit(main())
