"""The live Foxglove view: a foxglove-sdk WebSocket server (``ws://<host>:8765``, ``foxglove.websocket.v1``) fed
from the bus, with the channels and schemas of ``bikvil export-foxglove`` (:mod:`bikvil_shared.foxglove`).

    python -m bikvil_ingest.console.foxglove_live        # BIKVIL_CONSOLE_FOXGLOVE_PORT=8765

Open Foxglove → "Open connection" → Foxglove WebSocket → ``ws://localhost:8765``, then import the layout
``deploy/foxglove/bikvil.json``. Meshes of the robot description (``package://armar/…``) are served to the
client by the server's asset handler from the ``armar`` package.

Every message under ``bikvil/**`` is converted; controller states are thinned to ``foxglove_state_hz`` per robot
and camera frames to ``foxglove_image_hz`` per demo (the bus carries more than a viewer needs). Foxglove channels
are not latched, so the last robot description, task model, model graph and scene are sent again to a client that
subscribes to them.
"""
from __future__ import annotations

import json
import logging
import sys
import threading
import time

import foxglove

from bikvil_proto import decode
from bikvil_proto.codec import DecodeError
from bikvil_proto.controller import ControllerState
from bikvil_proto.perception import FrameBatch
from bikvil_shared import topics, urdf
from bikvil_shared.bus import Bus
from bikvil_shared.foxglove import FoxgloveChannels, Out

from .settings import ConsoleSettings

log = logging.getLogger("bikvil.foxglove")


def asset(uri: str) -> bytes | None:
    """The bytes of a ``package://armar/…`` mesh (None for any other URI or a path leaving the package)."""
    prefix = "package://armar/"
    if not uri.startswith(prefix):
        return None
    root = urdf.armar_package_root().resolve()
    f = (root / uri[len(prefix):]).resolve()
    if root not in f.parents or not f.is_file():
        return None
    return f.read_bytes()


class Bridge:
    """Bus → Foxglove channels. ``context``: the foxglove Context the channels log to (one per bridge)."""

    def __init__(self, bus: Bus, settings: ConsoleSettings, context: foxglove.Context | None = None):
        self.bus, self.s = bus, settings
        self.ctx = context or foxglove.Context()
        self.conv = FoxgloveChannels()
        self.channels: dict[tuple[str, str], foxglove.Channel] = {}
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()
        self._resend: set[str] = set()
        self._latest: dict[str, Out] = {}
        self.sent = 0

    def start(self) -> "Bridge":
        self.bus.subscribe_raw(topics.EVERYTHING, self._on_sample)
        return self

    def _due(self, what: str, hz: float) -> bool:
        now = time.monotonic()
        if now - self._last.get(what, 0.0) < 1.0 / hz:
            return False
        self._last[what] = now
        return True

    def _on_sample(self, sample) -> None:
        key = str(sample.key_expr)
        try:
            data = sample.payload.to_bytes()
            msg = decode(data)
        except DecodeError:
            return          # not a bikvil message (the recorder keeps raw payloads; a live view has no use)
        tag = msg.__struct_config__.tag
        if isinstance(msg, ControllerState) and not self._due(f"state/{msg.robot}", self.s.foxglove_state_hz):
            return
        if isinstance(msg, FrameBatch) and not self._due(f"frames/{key}", self.s.foxglove_image_hz):
            return
        try:
            outs = self.conv.convert(key, msg, time.time_ns())
        except Exception:  # noqa: BLE001 - one bad message must not stop the view
            log.exception("could not convert %s (%s)", key, tag)
            return
        for o in outs:
            if self.latched(o.topic):
                with self._lock:
                    self._latest[o.topic] = o
            self.log(o)

    @staticmethod
    def latched(topic: str) -> bool:
        """Channels whose last message a new subscriber gets at once (they change rarely): robot descriptions,
        task models and their graphs, accepted scenes."""
        return topic.endswith(("/robot_description", "/model/graph")) or topics.TASK_MODEL.matches(topic) \
            or topics.CONTROLLER_SCENE.matches(topic)

    def log(self, o: Out) -> None:
        with self._lock:
            ch = self.channels.get((o.topic, o.name))
            if ch is None:
                ch = foxglove.Channel(o.topic, schema=foxglove.Schema(name=o.name, encoding="jsonschema",
                                                                     data=json.dumps(o.schema).encode()),
                                      message_encoding="json", context=self.ctx)
                self.channels[(o.topic, o.name)] = ch
        ch.log(o.data, log_time=o.time_ns)
        self.sent += 1

    def resend(self) -> None:
        """Send the last message of every latched channel a client just subscribed to again."""
        with self._lock:
            todo, self._resend = [self._latest[t] for t in self._resend if t in self._latest], set()
        for o in todo:
            self.log(Out(o.topic, o.name, o.schema, o.data, time.time_ns()))

    def on_subscribe(self, topic: str) -> None:
        if self.latched(topic):
            with self._lock:
                self._resend.add(topic)


class _Listener(foxglove.ServerListener):
    def __init__(self, bridge: Bridge):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.on_subscribe(channel.topic)


def start(bus: Bus, settings: ConsoleSettings | None = None):
    """Start the bridge and its WebSocket server on ``bus``; returns the stop function."""
    s = settings or ConsoleSettings.from_env()
    ctx = foxglove.Context()
    bridge = Bridge(bus, s, ctx)
    server = foxglove.start_server(name="bikvil", host=s.foxglove_host, port=s.foxglove_port, context=ctx,
                                   server_listener=_Listener(bridge), asset_handler=asset)
    bridge.start()
    stop = threading.Event()

    def resend() -> None:
        while not stop.wait(0.1):
            bridge.resend()

    t = threading.Thread(target=resend, name="foxglove-latched", daemon=True)
    t.start()
    log.info("Foxglove WebSocket on ws://%s:%d (foxglove.websocket.v1)", s.foxglove_host, server.port)

    def stopper() -> None:
        stop.set()
        server.stop()

    stopper.server = server  # type: ignore[attr-defined]
    return stopper


def main() -> int:
    from bikvil_shared.service import run
    try:
        settings = ConsoleSettings.from_env()
    except ValueError as e:
        print(f"bikvil foxglove: {e}", file=sys.stderr)
        return 2
    return run("foxglove", lambda bus: start(bus, settings))


if __name__ == "__main__":
    sys.exit(main())

