"""MediaPipe on a rendered demo with ground truth (committed fixture, see make_fixture.py), and the service
on the real bus."""
from __future__ import annotations

import subprocess
import sys
import threading

import pytest

pytest.importorskip("mediapipe")

import numpy as np  # noqa: E402

from bikvil_proto import Progress  # noqa: E402
from bikvil_proto.perception import HandTracks  # noqa: E402
from bikvil_handpose.core import estimate_demo  # noqa: E402
from bikvil_shared.frames import assemble  # noqa: E402
from bikvil_handpose.settings import HandposeSettings  # noqa: E402
from bikvil_shared import topics  # noqa: E402
from helpers import wait_for  # noqa: E402


def _errors(hands: dict, truth: dict) -> dict[str, np.ndarray]:
    """Per hand, per frame and joint 3-D error (metres; NaN where not detected)."""
    return {h: np.linalg.norm(J - truth[f"hands_cam/{h}"], axis=2) for h, J in hands.items()}


def test_hand_keypoints_on_rendered_demo(fixture_demo):
    fb, truth = fixture_demo
    f = assemble([fb])
    rgb, depth, masks, cam = f.rgb, f.depth, f.masks, f.camera
    res = estimate_demo(rgb, depth, cam, HandposeSettings(), masks=masks,
                        hands=fb.hands, where="fixture")
    err = _errors(res.hands, truth)
    assert "left_hand" in err, f"no left hand found ({res.detections} detections)"
    seen = np.isfinite(err["left_hand"]).all(axis=1)
    med = float(np.nanmedian(err["left_hand"]))
    print(f"\nhandpose fixture: left hand in {seen.sum()}/{len(seen)} frames, median 3-D error {med * 1000:.1f} mm")
    assert seen.sum() >= 13
    assert med < 0.015
    # re-detection in enlarged crops finds the hand in frames the full-image detector missed
    # (both without gap filling, which would hide the difference)
    n = {}
    for roi in (False, True):
        r = estimate_demo(rgb, depth, cam,
                          HandposeSettings(roi_redetect=roi, fill_gap_frames=0), masks=masks, hands=fb.hands)
        n[roi] = int(np.isfinite(r.hands["left_hand"]).all(axis=(1, 2)).sum()) if "left_hand" in r.hands else 0
    print(f"handpose fixture without / with crop re-detection: {n[False]} / {n[True]} of {len(seen)} frames")
    assert n[False] < n[True] <= seen.sum()
    # handedness: every frame called left is the left hand (far from the right hand's truth)
    assert np.median(err["left_hand"][seen], axis=1).max() < 0.06
    if "right_hand" in err:  # MediaPipe rarely finds the rendered right hand here; if it does, it is right
        assert float(np.nanmedian(err["right_hand"])) < 0.06


class _Got:
    def __init__(self):
        self.items, self.lock = [], threading.Lock()

    def __call__(self, key, msg):
        with self.lock:
            self.items.append(msg)


def test_service_on_the_bus(bus_env, make_bus, fixture_demo):
    fb, truth = fixture_demo
    bus = make_bus("test-frames")
    hands, progress, status = _Got(), _Got(), _Got()
    bus.subscribe(topics.DEMO_HANDS, hands)
    bus.subscribe(topics.PROGRESS.all(service="handpose"), progress)
    bus.subscribe(topics.DEMO_STATUS, status)
    env = dict(bus_env, BIKVIL_LOG_LEVEL="WARNING")
    proc = subprocess.Popen([sys.executable, "-m", "bikvil_handpose"], env=env)
    try:
        assert wait_for(lambda: bus.alive("handpose"), 60)
        import msgspec
        key = topics.DEMO_FRAMES.key(task=fb.task, demo="fx1")
        half = fb.total // 2
        a = msgspec.structs.replace(fb, demo="fx1", rgb=fb.rgb[:half], depth=fb.depth[:half], masks=fb.masks[:half])
        b = msgspec.structs.replace(fb, demo="fx1", first=half, rgb=fb.rgb[half:], depth=fb.depth[half:],
                                    masks=fb.masks[half:])
        bus.put(key, b)  # out of order on purpose
        bus.put(key, a)
        # a demo whose hands came with the bundle is left alone; a broken one is reported failed
        bus.put(topics.DEMO_FRAMES.key(task=fb.task, demo="given"), msgspec.structs.replace(a, demo="given", total=half,
                                                                               hands_given=True))
        bus.put(topics.DEMO_FRAMES.key(task=fb.task, demo="broken"),
                msgspec.structs.replace(a, demo="broken", total=half, rgb=[b"junk"] * half))
        assert wait_for(lambda: hands.items, 180)
        msg = hands.items[0]
        assert msg.demo == "fx1" and msg.time.to_numpy().shape == (fb.total,)
        J = msg.hands["left_hand"].to_numpy()
        assert J.shape == (fb.total, 21, 3)
        assert float(np.nanmedian(np.linalg.norm(J - truth["hands_cam/left_hand"], axis=2))) < 0.015
        assert wait_for(lambda: any(s.demo == "broken" and s.stage == "failed" and s.service == "handpose"
                                    and "frame 0: rgb" in s.message for s in status.items), 90)
        assert not any(m.demo == "given" for m in hands.items)
        assert not any(p.job == "given" for p in progress.items)
    finally:
        proc.terminate()
        assert proc.wait(20) == 0


def test_frames_sent_again_while_queued_are_queued_once(make_bus, fixture_demo):
    """Ingest re-sends a demo's frames after its stage deadline; while the demo waits or is processed the copy is
    not queued again (a restarted service busy with one demo would otherwise redo it over and over)."""
    from bikvil_handpose.__main__ import HandposeService
    from bikvil_handpose.settings import HandposeSettings

    fb, _ = fixture_demo
    svc = HandposeService(make_bus("handpose"), HandposeSettings())   # worker not started: jobs wait
    for _ in range(3):
        svc.on_frames("k", fb)
    assert svc.worker.pending() == 1
    import msgspec
    svc.on_frames("k", msgspec.structs.replace(fb, demo="other"))
    assert svc.worker.pending() == 2
