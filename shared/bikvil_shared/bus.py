"""The bikvil bus: a Zenoh session from configuration, typed publish/subscribe/query, liveliness.

Every payload is a msgpack-encoded message of ``bikvil_proto``. A subscriber or queryable never
crashes on a bad payload: the payload is rejected, logged with the field that is wrong, and
counted in :attr:`Bus.rejected`.

    bus = Bus("learner")                       # joins with BusConfig.from_env()
    bus.subscribe(topics.DEMO_TRAJECTORY, on_traj)          # every demo; decoded as the topic's type
    bus.subscribe(topics.DEMO_TRAJECTORY.all(task="pour"), on_traj)   # a Key also carries its topic
    pub = bus.publisher(topics.TASK_MODEL.key(task="pour"), block=True)
    pub.put(update)                            # a message of another type than the topic's: TypeError
    bus.close()

A key argument is a ``str``, a :class:`~bikvil_shared.topics.Key` (from ``Topic.key``/``Topic.all``) or a
:class:`~bikvil_shared.topics.Topic` (subscriptions: all its keys; publishing: a topic without placeholders).
"""
from __future__ import annotations

import json
import logging
import os
import threading
from collections import Counter
from typing import Any, Callable

import zenoh

from bikvil_proto import Ack, ErrorReply, decode, encode
from bikvil_proto.codec import DecodeError

from . import topics
from .config import MAX_MESSAGE_SIZE, BusConfig

log = logging.getLogger("bikvil.bus")

def _topic(key: Any) -> topics.Topic | None:
    return key if isinstance(key, topics.Topic) else getattr(key, "topic", None)


def _wild(key: Any) -> str:
    """A key expression to listen on: a Topic means all of its keys."""
    return str(key.all() if isinstance(key, topics.Topic) else key)


def _concrete(key: Any) -> str:
    """A key expression to send on: a Topic must have no placeholders."""
    return str(key.key() if isinstance(key, topics.Topic) else key)


def _type_of(key: Any, given: Any) -> Any:
    t = _topic(key)
    return given if given is not None or t is None else t.type


def check_type(key: Any, msg: Any) -> None:
    """TypeError when ``msg`` is not the message type of the topic ``key`` was built from."""
    t = _topic(key)
    if t is None or t.type is None or isinstance(msg, (bytes, bytearray, memoryview)) or isinstance(msg, t.type):
        return
    raise TypeError(f"{key}: {t.pattern} carries {t.type.__name__}, not {type(msg).__name__}")


def zenoh_config(cfg: BusConfig, role: str = "") -> zenoh.Config:
    """A Zenoh config: mode, endpoints, scouting, large-message limits, timestamps; TLS with mutual
    authentication as ``role`` when ``BIKVIL_TLS_DIR`` is set (:mod:`bikvil_shared.tls`)."""
    from . import tls
    if cfg.config_file:
        c = zenoh.Config.from_file(cfg.config_file)
    else:
        c = zenoh.Config()
    c.insert_json5("mode", json.dumps(cfg.mode))
    c.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast))
    listen = list(cfg.listen or (["tcp/0.0.0.0:7447"] if cfg.mode == "router" else []))
    connect, listen = tls.apply(c, cfg.mode, list(cfg.connect), listen, tls.TlsSettings.from_env(role))
    if cfg.mode == "router":
        c.insert_json5("listen/endpoints", json.dumps(listen))
        if connect:  # other routers to mesh with
            c.insert_json5("connect/endpoints", json.dumps(connect))
    else:
        c.insert_json5("connect/endpoints", json.dumps(connect))
        if listen:
            c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_SIZE))
    c.insert_json5("timestamping/enabled", json.dumps({"router": True, "peer": True, "client": True}))
    return c


class Publisher:
    """A typed publisher; ``block=True`` means congestion control BLOCK (never drops)."""

    def __init__(self, session: zenoh.Session, key: Any, block: bool):
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.key = key
        self._pub = session.declare_publisher(_concrete(key), congestion_control=cc)

    def put(self, msg: Any) -> None:
        check_type(self.key, msg)
        self._pub.put(msg if isinstance(msg, (bytes, bytearray)) else encode(msg))

    def undeclare(self) -> None:
        self._pub.undeclare()


class Bus:
    """One service instance on the bus, announced by a liveliness token ``bikvil/alive/<service>/<instance>``."""

    def __init__(self, service: str, config: BusConfig | None = None, instance: str | None = None,
                 announce: bool = True):
        self.service = service
        self.config = config or BusConfig.from_env()
        self.instance = instance or os.environ.get("BIKVIL_INSTANCE") or f"{service}-{os.getpid()}"
        topics.check_name("instance", self.instance)
        self.session = zenoh.open(zenoh_config(self.config, service))
        self.rejected: Counter[str] = Counter()
        from .metrics import Metrics
        self.metrics = Metrics(service, self.instance, self)   #: counts and latencies (status query, /metrics)
        self._entities: list[Any] = []
        self._lock = threading.Lock()
        self._closed = False
        self.token = None
        if announce:
            self.announce()

    def announce(self) -> None:
        """Declare the liveliness token (once). A service calls it only after its subscribers and queryables
        exist (:func:`bikvil_shared.service.run`): whoever reacts to the token then reaches them."""
        if self.token is None:
            self.token = self.session.liveliness().declare_token(
                topics.ALIVE.key(service=self.service, instance=self.instance))

    # -- publishing -------------------------------------------------------------------------------
    def publisher(self, key: Any, block: bool = True) -> Publisher:
        p = Publisher(self.session, key, block)
        self._entities.append(p)
        return p

    def put(self, key: Any, msg: Any, block: bool = True) -> None:
        check_type(key, msg)
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.session.put(_concrete(key), msg if isinstance(msg, (bytes, bytearray)) else encode(msg), congestion_control=cc)

    # -- receiving --------------------------------------------------------------------------------
    def _reject(self, key: str, err: Exception) -> None:
        with self._lock:
            self.rejected[key] += 1
        log.warning("rejected message on %s: %s", key, err)

    def subscribe(self, key: Any, callback: Callable[[str, Any], None], type: Any = None):
        """Call ``callback(key, message)`` for each valid message; bad payloads are rejected and counted.

        ``type`` defaults to the message type of the topic of ``key`` (any registered message otherwise)."""
        type = _type_of(key, type)

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            try:
                msg = decode(sample.payload.to_bytes(), type)
            except DecodeError as e:
                self._reject(k, e)
                return
            try:
                callback(k, msg)
            except Exception:  # a handler bug must not kill the session's thread
                log.exception("handler for %s failed", k)

        s = self.session.declare_subscriber(_wild(key), on_sample)
        self._entities.append(s)
        return s

    def subscribe_raw(self, key: Any, callback: Callable[[zenoh.Sample], None]):
        """Call ``callback(sample)`` with the raw Zenoh sample (recorder)."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(sample)
            except Exception:
                log.exception("raw handler for %s failed", sample.key_expr)

        s = self.session.declare_subscriber(_wild(key), on_sample)
        self._entities.append(s)
        return s

    def queryable(self, key: Any, handler: Callable[[str, Any], Any], type: Any = None, complete: bool = True):
        """Answer queries on ``key``: ``handler(key, request)`` returns the reply message.

        A query without payload passes ``request=None``. A bad payload or a handler exception is
        answered with an :class:`ErrorReply` that says what is wrong. ``type`` defaults to the topic's type.
        """
        type = _type_of(key, type)

        def on_query(query: zenoh.Query) -> None:
            k = str(query.key_expr)
            try:
                req = None
                if query.payload is not None and len(query.payload.to_bytes()):
                    req = decode(query.payload.to_bytes(), type)
                reply = handler(k, req)
            except DecodeError as e:
                self._reject(k, e)
                reply = ErrorReply(code="bad_request", message=str(e))
            except ValueError as e:
                reply = ErrorReply(code="refused", message=str(e))
            except Exception as e:
                log.exception("query handler for %s failed", k)
                reply = ErrorReply(code="internal", message=f"{type_name(e)}: {e}")
            if reply is not None:
                try:
                    query.reply(query.key_expr, reply if isinstance(reply, (bytes, bytearray)) else encode(reply),
                                congestion_control=zenoh.CongestionControl.BLOCK)  # acks are never dropped
                except Exception:
                    log.exception("could not reply on %s", k)
            # finish the query now: zenoh sends its final (and the asker's consolidation delivers the reply) only
            # once the Query is dropped, and a logged exception's traceback can keep it alive (10 s under pytest)
            query.drop()

        q = self.session.declare_queryable(_wild(key), on_query, complete=complete)
        self._entities.append(q)
        return q

    def request(self, key: Any, msg: Any = None, type: Any = None, timeout: float = 10.0) -> Any:
        """Send a query and return the first decoded reply; TimeoutError if nobody answers."""
        key = _concrete(key)
        payload = None if msg is None else (msg if isinstance(msg, (bytes, bytearray)) else encode(msg))
        for rep in self.session.get(key, payload=payload, timeout=timeout,
                                    congestion_control=zenoh.CongestionControl.BLOCK):
            if rep.ok is not None:
                return decode(rep.ok.payload.to_bytes(), type)
            raise RuntimeError(f"query {key} failed: {rep.err.payload.to_bytes()!r}")
        raise TimeoutError(f"no reply on {key} within {timeout} s (is the service running?)")

    def request_all(self, key: Any, msg: Any = None, timeout: float = 5.0) -> list[Any]:
        """Every decoded reply of every queryable matching ``key`` within ``timeout`` s (no consolidation: the
        queryables answer on the query's own key, which would keep only one of them)."""
        key = _wild(key)
        payload = None if msg is None else encode(msg)
        out = []
        for rep in self.session.get(key, payload=payload, timeout=timeout,
                                    consolidation=zenoh.ConsolidationMode.NONE):
            if rep.ok is not None:
                try:
                    out.append(decode(rep.ok.payload.to_bytes()))
                except DecodeError as e:
                    self._reject(key, e)
        return out

    # -- health -----------------------------------------------------------------------------------
    def alive(self, service: str = "*", timeout: float = 2.0) -> list[tuple[str, str]]:
        """(service, instance) of every live token under ``bikvil/alive/<service>/*``."""
        out = []
        pattern = topics.ALIVE.all() if service == "*" else topics.ALIVE.all(service=service)
        for rep in self.session.liveliness().get(pattern, timeout=timeout):
            if rep.ok is not None:
                try:
                    n = topics.ALIVE.parse(str(rep.ok.key_expr))
                except ValueError as e:
                    log.warning("liveliness: %s", e)
                    continue
                out.append((n["service"], n["instance"]))
        return sorted(set(out))

    def watch_alive(self, callback: Callable[[str, str, bool], None], history: bool = True):
        """``callback(service, instance, alive)`` whenever a token appears (True) or vanishes (False)."""

        def on_sample(s: zenoh.Sample) -> None:
            try:
                n = topics.ALIVE.parse(str(s.key_expr))
            except ValueError as e:
                log.warning("liveliness: %s", e)
                return
            try:
                callback(n["service"], n["instance"], s.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness handler failed")

        sub = self.session.liveliness().declare_subscriber(topics.ALIVE.all(), on_sample, history=history)
        self._entities.append(sub)
        return sub

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except Exception:
                pass
        if self.token is not None:
            try:
                self.token.undeclare()
            except Exception:
                pass
        self.session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def type_name(e: BaseException) -> str:
    return type(e).__name__


def ok(message: str = "", **detail: Any) -> Ack:
    return Ack(ok=True, message=message, detail=detail)


def refuse(code: str, message: str) -> ErrorReply:
    return ErrorReply(code=code, message=message)
