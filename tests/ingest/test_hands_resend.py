"""Ingest's hand re-publish on the real bus: frames of a demo whose hands are stored are re-sent with
``hands_given`` (handpose skips them), so ingest first puts the stored HandTracks on ``topics.DEMO_HANDS`` again:
a restarted tracker gets them before the frames."""
from __future__ import annotations

import threading

import httpx
import numpy as np

from bikvil_proto import NDArray, decode
from bikvil_proto.perception import FrameBatch, HandTracks
from bikvil_shared import topics
from helpers import wait_for

INSTANCE = "ingest-resend"
T = 7


class Arrivals:
    """Every message under ``bikvil/demo/**`` in arrival order (one subscriber: one ordered stream)."""

    def __init__(self):
        self.items, self.lock = [], threading.Lock()

    def __call__(self, key, msg):
        with self.lock:
            self.items.append(msg)

    def since(self, n: int, demo: str) -> list:
        with self.lock:
            return [m for m in self.items[n:] if isinstance(m, (FrameBatch, HandTracks)) and m.demo == demo]

    def frames(self, n: int, demo: str) -> int:
        return sum(len(m.rgb) for m in self.since(n, demo) if isinstance(m, FrameBatch))


def _handpose_result(demo: str, fps: float) -> HandTracks:
    hands = np.full((T, 21, 3), np.nan, np.float32)
    hands[1:] = np.random.default_rng(3).normal(0, 0.03, (T - 1, 21, 3)) + [0.1, 0, 0.6]
    return HandTracks(task="pour", demo=demo, time=NDArray.from_numpy(np.arange(T) / fps),
                      hands={"right_hand": NDArray.from_numpy(hands)},
                      score={"right_hand": NDArray.from_numpy(np.linspace(0.5, 0.9, T).astype(np.float32))})


def _same_hands(a: HandTracks, b: HandTracks) -> None:
    assert (a.task, a.demo) == (b.task, b.demo)
    np.testing.assert_array_equal(a.time.to_numpy(), b.time.to_numpy())
    assert a.hands.keys() == b.hands.keys() and a.score.keys() == b.score.keys()
    for h in a.hands:
        np.testing.assert_array_equal(a.hands[h].to_numpy(), b.hands[h].to_numpy())   # NaN rows included
    for h in a.score:
        np.testing.assert_array_equal(a.score[h].to_numpy(), b.score[h].to_numpy())


def test_stored_hands_republished_before_resent_frames(ingest_server, make_bus, make_bundle):
    bus = make_bus("test-perception")
    got = Arrivals()
    bus.subscribe("bikvil/demo/*/*/**", got)
    srv = ingest_server(BIKVIL_INGEST_BATCH_FRAMES="3", BIKVIL_INSTANCE=INSTANCE)
    r = srv.upload(make_bundle(n=T, hands=False, seed=21))
    assert r.status_code == 201, r.text
    demo = r.json()["id"]
    # first send: no hands in the bundle, so handpose is asked (hands_given False) and no HandTracks goes out
    assert wait_for(lambda: got.frames(0, demo) == T, 20)
    first = got.since(0, demo)
    assert all(isinstance(m, FrameBatch) and not m.hands_given for m in first), first
    fps = first[0].fps

    # handpose answers; ingest stores it and waits for tracking
    sent = _handpose_result(demo, fps)
    bus.put(topics.DEMO_HANDS.key(task="pour", demo=demo), sent)
    demo_url = f"{srv.url}/v1/demos/{demo}"
    assert wait_for(lambda: "handpose" in httpx.get(demo_url).json()["stages_done"], 10)
    assert httpx.get(demo_url).json()["stage"] == "tracking"
    stored = decode((srv.env_path() / "ingest" / "results" / demo / "hands.msgpack").read_bytes(), HandTracks)
    _same_hands(stored, sent)

    # tracking (re)starts: its liveliness token appears and ingest re-sends the demo
    mark = len(got.items)
    make_bus("tracking", instance="tracking-restarted")
    assert wait_for(lambda: got.frames(mark, demo) == T, 20), got.since(mark, demo)
    again = got.since(mark, demo)
    assert isinstance(again[0], HandTracks), f"the re-send began with {type(again[0]).__name__}, not the hands"
    assert [type(m) for m in again[1:]] == [FrameBatch] * (len(again) - 1), again
    assert all(fb.hands_given for fb in again[1:])
    hands = again[0]
    assert hands.header.source == INSTANCE    # ingest's own re-send (its subscriber does not store it again)
    _same_hands(hands, stored)
    _same_hands(hands, sent)
