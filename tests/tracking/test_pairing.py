"""Pairing a demo's complete frames with its HandTracks (bikvil_tracking.pairing): no bus, times passed in."""
import numpy as np
import pytest

from bikvil_proto.common import NDArray
from bikvil_proto.perception import HandTracks
from bikvil_tracking.pairing import HandsError, HandsPairing, fit_frames, hands_of


def _msg(T=5, shape=None, fill=0.1):
    a = np.full(shape or (T, 21, 3), fill, np.float32)
    a[1] = np.nan                                        # a frame where the hand was not found
    return HandTracks(task="t", demo="d0", time=NDArray.from_numpy(np.arange(T) / 15.0),
                      hands={"left_hand": NDArray.from_numpy(a)})


class Frames(list):
    """Stands in for a demo's complete frames: the pairing only needs their count (``len``)."""


B, B2 = Frames([0] * 5), Frames([1] * 5)
H = {"left_hand": np.zeros((5, 21, 3))}


def test_frames_wait_for_hands_that_come_later():
    p = HandsPairing(wait_s=120, count=len)
    assert p.frames(("t", "d0"), B, now=0.0) is None and p.waiting == [("t", "d0")]
    assert p.hands(("t", "d1"), H, now=1.0) is None               # another demo: kept for its frames
    job = p.hands(("t", "d0"), H, now=2.0)
    assert job[0] is B and job[1] is H and p.waiting == []
    assert p.due(now=500.0) == []                                 # paired: no deadline job after it
    assert p.frames(("t", "d1"), B2, now=3.0) == (B2, H)          # hands first (ingest's pass-through)
    assert p.rejected == []


def test_hands_of_another_length_are_dropped_and_the_frames_keep_waiting():
    p = HandsPairing(wait_s=120, count=len)
    p.frames(("t", "d0"), B, now=0.0)
    assert p.hands(("t", "d0"), {"left_hand": np.zeros((4, 21, 3))}, now=1.0) is None
    assert p.waiting == [("t", "d0")] and "hands/left_hand: 4 frames, but the demo has 5" in p.rejected[0]
    assert p.hands(("t", "d0"), H, now=2.0) == (B, H)
    p.hands(("t", "d1"), {"right_hand": np.zeros((6, 21, 3))}, now=3.0)   # before its frames
    assert p.frames(("t", "d1"), B2, now=4.0) is None and len(p.rejected) == 2 and "t/d1" in p.rejected[1]


def test_without_hands_the_demo_goes_after_the_wait_and_a_resend_keeps_the_deadline():
    p = HandsPairing(wait_s=120, count=len)
    p.frames(("t", "d0"), B, now=10.0)
    assert p.due(now=100.0) == []
    assert p.frames(("t", "d0"), B2, now=100.0) is None           # frames re-sent while waiting
    assert p.due(now=129.9) == []
    assert p.due(now=130.0) == [(B2, None)]
    assert p.due(now=200.0) == [] and p.waiting == []


def test_no_wait_tracks_at_once_and_old_hands_are_bounded():
    assert HandsPairing(wait_s=0, count=len).frames(("t", "d0"), B, now=0.0) == (B, None)
    p = HandsPairing(wait_s=5, count=len, max_pending=2)
    hs = [{"left_hand": np.full((5, 21, 3), i)} for i in range(3)]
    for i in range(3):
        p.hands(("t", f"d{i}"), hs[i], now=0.0)
    assert p.frames(("t", "d0"), B, now=1.0) is None              # the oldest hands were dropped
    assert p.frames(("t", "d2"), B2, now=1.0) == (B2, hs[2])


def test_hands_of_checks_shape_and_values():
    h = hands_of(_msg(T=5))
    assert h["left_hand"].shape == (5, 21, 3) and np.isnan(h["left_hand"][1]).all()
    assert fit_frames(h, 5, "demo t/d0") is h
    with pytest.raises(HandsError, match="hands/left_hand: 5 frames, but the demo has 7"):
        fit_frames(h, 7, "demo t/d0")
    with pytest.raises(HandsError, match=r"HandTracks of t/d0: hands/left_hand: shape \(5, 20, 3\)"):
        hands_of(_msg(T=5, shape=(5, 20, 3)))
    with pytest.raises(HandsError, match="shape .*for its 5 time stamps"):
        hands_of(HandTracks(task="t", demo="d0", time=NDArray.from_numpy(np.arange(5.0)),
                            hands={"left_hand": NDArray.from_numpy(np.zeros((4, 21, 3), np.float32))}))
    with pytest.raises(HandsError, match="infinite keypoints"):
        hands_of(_msg(T=5, fill=np.inf))
