"""``python -m bikvil_controller --robot armar6 [--plant kinematic|mujoco|bridge] [--heartbeat-timeout S]
[--bridge-timeout S] [--no-watchdog] [--state-rate HZ]``"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from bikvil_shared import topics
from bikvil_shared.service import run

from .service import ControllerService
from .settings import ControllerSettings


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bikvil_controller", description="Bi-KAC controller service")
    try:
        env = ControllerSettings.load()     # BIKVIL_CONTROLLER_*, BIKVIL_PLANT, BIKVIL_HEARTBEAT_TIMEOUT
    except ValueError as e:
        ap.error(str(e))
    ap.add_argument("--robot", default=env.service.robot, help="robot name in the key expressions")
    ap.add_argument("--plant", default=env.service.plant, choices=["kinematic", "mujoco", "bridge"])
    ap.add_argument("--heartbeat-timeout", type=float, default=env.runner.heartbeat_timeout,
                    help="halt when the operator's heartbeat is older than this (s)")
    ap.add_argument("--no-watchdog", action="store_true", default=not env.runner.watchdog,
                    help="run without an operator heartbeat")
    ap.add_argument("--bridge-timeout", type=float, default=env.service.bridge_timeout,
                    help="bridge plant: halt when joint states are older than this (s)")
    ap.add_argument("--state-rate", type=float, default=env.service.state_rate, help="state stream rate (Hz)")
    a = ap.parse_args(argv)
    if a.heartbeat_timeout <= 0 or a.state_rate <= 0 or a.bridge_timeout <= 0:
        ap.error("--heartbeat-timeout, --bridge-timeout and --state-rate must be > 0")
    try:
        topics.check_name("robot", a.robot)
    except ValueError as e:
        ap.error(str(e))
    rs = replace(env.runner, heartbeat_timeout=a.heartbeat_timeout, watchdog=not a.no_watchdog)
    ss = replace(env.service, robot=a.robot, plant=a.plant, state_rate=a.state_rate, bridge_timeout=a.bridge_timeout)

    def start(bus):
        svc = ControllerService(bus, ss, rs)
        return svc.stop

    return run("controller", start)


if __name__ == "__main__":
    sys.exit(main())
