"""Configuration from environment variables (``BIKVIL_*``), with the embedded defaults.

| variable | meaning | default |
|---|---|---|
| BIKVIL_ZENOH_MODE | peer, client or router | peer |
| BIKVIL_ZENOH_CONNECT | comma-separated endpoints to connect to | tcp/127.0.0.1:7447 |
| BIKVIL_ZENOH_LISTEN | comma-separated endpoints to listen on | (none for peer/client) |
| BIKVIL_ZENOH_MULTICAST | multicast scouting on/off | off |
| BIKVIL_ZENOH_CONFIG | a json5 file merged in first (full Zenoh config) | |
| BIKVIL_DATA_DIR | where demos, models and recordings live | ./data |
| BIKVIL_LOG_LEVEL | DEBUG, INFO, WARNING, ... | INFO |
| BIKVIL_INSTANCE | this service instance's name (liveliness) | <service>-<pid> |
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Mapping, Optional

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: receive size limit for one message (Zenoh drops larger ones silently)
MAX_MESSAGE_SIZE = 1 << 30


@dataclass
class BusConfig:
    """How a service joins the bus (``BIKVIL_ZENOH_*``, read by :func:`bikvil_shared.settings.load`)."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = field(default_factory=list)
    multicast: bool = False
    config_file: Optional[str] = None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **override) -> "BusConfig":
        from .settings import load
        return load(cls, "zenoh", env, aliases={"BIKVIL_ZENOH_CONFIG": "config_file"}, **override)


def data_dir(env: dict[str, str] | None = None) -> Path:
    e = os.environ if env is None else env
    return Path(e.get("BIKVIL_DATA_DIR", "data")).resolve()
