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

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
#: receive size limit for one message (Zenoh drops larger ones silently)
MAX_MESSAGE_SIZE = 1 << 30


def _split(v: str | None) -> list[str]:
    return [x.strip() for x in (v or "").split(",") if x.strip()]


@dataclass
class BusConfig:
    """How a service joins the bus."""

    mode: str = "peer"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = field(default_factory=list)
    multicast: bool = False
    config_file: str | None = None

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **override) -> "BusConfig":
        e = os.environ if env is None else env
        c = cls(
            mode=e.get("BIKVIL_ZENOH_MODE", "peer"),
            connect=_split(e.get("BIKVIL_ZENOH_CONNECT")) or [DEFAULT_ROUTER],
            listen=_split(e.get("BIKVIL_ZENOH_LISTEN")),
            multicast=e.get("BIKVIL_ZENOH_MULTICAST", "off").lower() in ("1", "on", "true", "yes"),
            config_file=e.get("BIKVIL_ZENOH_CONFIG") or None,
        )
        for k, v in override.items():
            setattr(c, k, v)
        if c.mode not in ("peer", "client", "router"):
            raise ValueError(f"BIKVIL_ZENOH_MODE must be peer, client or router, not {c.mode!r}")
        return c


def data_dir(env: dict[str, str] | None = None) -> Path:
    e = os.environ if env is None else env
    return Path(e.get("BIKVIL_DATA_DIR", "data")).resolve()
