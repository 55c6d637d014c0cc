"""Settings of the web console and the live Foxglove bridge (``BIKVIL_CONSOLE_<FIELD>``, or a settings file in
``BIKVIL_CONSOLE_SETTINGS``; :func:`bikvil_shared.settings.load`)."""
from __future__ import annotations

from dataclasses import dataclass

from bikvil_shared import settings


@dataclass
class ConsoleSettings:
    """Defaults suit one operator watching one robot over a LAN."""

    enabled: bool = True
    """Serve the console at ``/`` (its API under ``/v1/console``)."""
    robot: str = "armar6"
    """Robot the page opens with (any robot name can be chosen in the page)."""
    operator: str = "console"
    """Operator name sent with commands and heartbeats."""
    heartbeat_hz: float = 50.0
    """Heartbeats per second sent for a robot while a page holds its lease (the controller needs ≥ 20 Hz,
    docs/controller.md)."""
    heartbeat_lease_s: float = 1.0
    """How long one page ping keeps the heartbeat going (s); the page pings 4× per second, so a closed or frozen
    page stops the heartbeat within this time and the controller's watchdog halts the arms."""
    state_hz: float = 15.0
    """Controller states per second forwarded to each page (the bus carries ≥ 50 Hz)."""
    command_timeout_s: float = 10.0
    """How long a controller command waits for the controller's answer (s)."""
    graph_timeout_s: float = 20.0
    """How long the graph picture waits for the learner's answer (s; the first render of a revision is slow)."""
    revisions_kept: int = 200
    """Model revisions (with their diffs) kept per task for the revision history."""
    client_queue: int = 512
    """Events buffered per page; a page that falls further behind is sent a ``resync`` and reloads."""
    foxglove_host: str = "0.0.0.0"
    """Where the live Foxglove bridge listens (its own process)."""
    foxglove_port: int = 8765
    """Port of the live Foxglove bridge (ws://host:8765, subprotocol foxglove.websocket.v1)."""
    foxglove_state_hz: float = 30.0
    """Controller states per second turned into transforms and scene entities by the bridge."""
    foxglove_image_hz: float = 10.0
    """Camera frames per second forwarded by the bridge (per demo)."""

    def check(self) -> "ConsoleSettings":
        for name in ("heartbeat_hz", "heartbeat_lease_s", "state_hz", "command_timeout_s", "graph_timeout_s",
                     "foxglove_state_hz", "foxglove_image_hz"):
            if not getattr(self, name) > 0:
                raise settings.SettingsError(f"console setting {name} must be > 0, got {getattr(self, name)}")
        for name in ("revisions_kept", "client_queue"):
            if getattr(self, name) < 1:
                raise settings.SettingsError(f"console setting {name} must be ≥ 1, got {getattr(self, name)}")
        if not 0 <= self.foxglove_port < 65536:
            raise settings.SettingsError(f"console setting foxglove_port must be a port, got {self.foxglove_port}")
        return self

    @classmethod
    def from_env(cls, env=None, **override) -> "ConsoleSettings":
        return settings.load(cls, "console", env, **override).check()
