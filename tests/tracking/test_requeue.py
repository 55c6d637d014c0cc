"""Frames of one demo sent again while it waits or is tracked (ingest re-sends after its stage deadline) are not
queued a second time: a restarted tracker busy with one demo would otherwise track it over and over."""
from bikvil_tracking.frames import encode_frames
from bikvil_tracking.service import TrackingService
from bikvil_tracking.settings import TrackingSettings
from scene import two_box_demo


def test_a_demo_sent_again_while_queued_is_queued_once(make_bus, tmp_path):
    # worker not started: jobs wait; no wait for hands (see the test below)
    svc = TrackingService(make_bus("tracking"), TrackingSettings(hands_wait_s=0), root=tmp_path)
    f, _ = two_box_demo(T=4, W=64, H=48, with_masks=False)
    for _ in range(3):                                        # the first send and two re-sends after deadlines
        for first in range(0, f.T, 2):
            svc.on_batch("k", encode_frames(f, first, 2))
    assert svc.worker.pending() == 1
    other, _ = two_box_demo(T=4, W=64, H=48, with_masks=False, demo="d1")
    for first in range(0, other.T, 2):
        svc.on_batch("k", encode_frames(other, first, 2))
    assert svc.worker.pending() == 2                          # another demo is queued as usual


def test_a_demo_sent_again_while_it_waits_for_its_hands_waits_once(make_bus, tmp_path):
    svc = TrackingService(make_bus("tracking"), TrackingSettings(hands_wait_s=600), root=tmp_path)
    f, _ = two_box_demo(T=4, W=64, H=48, with_masks=False)
    for _ in range(2):
        for first in range(0, f.T, 2):
            svc.on_batch("k", encode_frames(f, first, 2))
    assert svc.pairing.waiting == [(f.task, f.demo)] and svc.worker.pending() == 0
