"""The controller's settings, read by :func:`bikvil_shared.settings.load`.

``service``: :class:`.service.ServiceSettings` (robot, plant, state rate, timeouts); ``runner``:
:class:`.runner.RunnerSettings` (control period, watchdog, Bi-KAC gains and limits). Variables:
``BIKVIL_CONTROLLER_<GROUP>_<FIELD>`` or, for a name found once, ``BIKVIL_CONTROLLER_<FIELD>``
(e.g. ``BIKVIL_CONTROLLER_STATE_RATE=100``); a file in ``BIKVIL_CONTROLLER_SETTINGS``; and the short
``BIKVIL_PLANT`` and ``BIKVIL_HEARTBEAT_TIMEOUT`` kept from earlier releases.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from bikvil_shared import settings

from .runner import RunnerSettings
from .service import ServiceSettings

ALIASES = {"BIKVIL_PLANT": "service.plant", "BIKVIL_HEARTBEAT_TIMEOUT": "runner.heartbeat_timeout"}


@dataclass
class ControllerSettings:
    service: ServiceSettings = field(default_factory=ServiceSettings)
    runner: RunnerSettings = field(default_factory=RunnerSettings)

    @classmethod
    def load(cls, env: Mapping[str, str] | None = None) -> "ControllerSettings":
        s = settings.load(cls, "controller", env, aliases=ALIASES)
        if not 0.0 <= s.service.spin_before_deadline < s.runner.dt:
            raise ValueError(f"BIKVIL_CONTROLLER_SPIN_BEFORE_DEADLINE must be at least 0 and below the control period "
                             f"{s.runner.dt} s, not {s.service.spin_before_deadline}")
        if s.service.switch_interval <= 0.0:
            raise ValueError(f"BIKVIL_CONTROLLER_SWITCH_INTERVAL must be above 0, not {s.service.switch_interval}")
        return s
