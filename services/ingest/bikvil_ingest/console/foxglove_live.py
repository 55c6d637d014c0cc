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

foxglove-sdk (≤ 0.30.3) sends a new channel's ``advertise`` to a connected client before it registers the channel for
that client's subscriptions: a client that answers at once (more likely on a loaded host) is refused ("unknown
channel", a status error and an ERROR record of logger ``foxglove.websocket.connected_client``) and, like the
Foxglove app, never asks again, so the channel stays silent for it. The bridge reads those records and re-creates
such a channel (a new id, advertised to every client again; clients subscribe by topic).
"""
from __future__ import annotations

import json
import logging
import queue
import re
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
SDK_CLIENT_LOGGER = "foxglove.websocket.connected_client"
_REFUSED = re.compile(r"subscribe to unknown channel: (\d+)")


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
        self._schemas: dict[tuple[str, str], dict] = {}
        self.refused: queue.SimpleQueue[int] = queue.SimpleQueue()
        """Ids of channels the SDK refused a client's subscription to (filled by :class:`Refusals`)."""
        self.sent = 0
        self.readvertised = 0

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

    def _open(self, key: tuple[str, str]) -> foxglove.Channel:
        """A new channel for ``key`` = (topic, schema name) in the context (advertised to every client)."""
        ch = foxglove.Channel(key[0], schema=foxglove.Schema(name=key[1], encoding="jsonschema",
                                                             data=json.dumps(self._schemas[key]).encode()),
                              message_encoding="json", context=self.ctx)
        self.channels[key] = ch
        return ch

    def log(self, o: Out) -> None:
        with self._lock:
            ch = self.channels.get((o.topic, o.name))
            if ch is None:
                self._schemas[(o.topic, o.name)] = o.schema
                ch = self._open((o.topic, o.name))
        ch.log(o.data, log_time=o.time_ns)
        self.sent += 1

    def readvertise(self) -> int:
        """Close and re-create every channel a subscription was refused to (see the module's docstring); a new
        subscriber of a latched one gets its last message again. Returns how many channels were re-created."""
        with self._lock:
            ids: set[int] = set()
            while True:
                try:
                    ids.add(self.refused.get_nowait())
                except queue.Empty:
                    break
            todo = [key for key, ch in self.channels.items() if ch.id() in ids]
            for key in todo:
                self.channels[key].close()
                ch = self._open(key)
                log.info("channel %s: a client's subscription was refused by foxglove-sdk; advertised again as "
                         "channel %d", key[0], ch.id())
        self.readvertised += len(todo)
        return len(todo)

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


class Refusals(logging.Handler):
    """Puts the channel id of every refused subscription the SDK logs to ``sink``. It never blocks: the SDK logs
    while it holds a client's channel lock, which creating a channel needs too."""

    def __init__(self, sink: queue.SimpleQueue):
        super().__init__(logging.ERROR)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        m = _REFUSED.search(record.getMessage())
        if m:
            self.sink.put(int(m.group(1)))


class _Listener(foxglove.ServerListener):
    def __init__(self, bridge: Bridge):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.on_subscribe(channel.topic)


def serve(bridge: Bridge, s: ConsoleSettings):
    """The WebSocket server of ``bridge`` (its context) and the thread that re-advertises refused channels and
    re-sends latched ones every 0.1 s; returns the stop function (``.server``: the server)."""
    refusals = Refusals(bridge.refused)
    sdk_log = logging.getLogger(SDK_CLIENT_LOGGER)
    sdk_log.addHandler(refusals)
    if not sdk_log.isEnabledFor(logging.ERROR):
        sdk_log.setLevel(logging.ERROR)
    server = foxglove.start_server(name="bikvil", host=s.foxglove_host, port=s.foxglove_port, context=bridge.ctx,
                                   server_listener=_Listener(bridge), asset_handler=asset)
    stop = threading.Event()

    def upkeep() -> None:
        while not stop.wait(0.1):
            bridge.readvertise()
            bridge.resend()

    threading.Thread(target=upkeep, name="foxglove-upkeep", daemon=True).start()

    def stopper() -> None:
        stop.set()
        server.stop()
        sdk_log.removeHandler(refusals)

    stopper.server = server  # type: ignore[attr-defined]
    return stopper


def start(bus: Bus, settings: ConsoleSettings | None = None):
    """Start the bridge and its WebSocket server on ``bus``; returns the stop function."""
    s = settings or ConsoleSettings.from_env()
    bridge = Bridge(bus, s, foxglove.Context())
    stopper = serve(bridge, s)
    bridge.start()
    log.info("Foxglove WebSocket on ws://%s:%d (foxglove.websocket.v1)", s.foxglove_host, stopper.server.port)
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

