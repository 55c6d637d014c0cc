"""The shared service runtime: FrameBatch assembler, pinhole camera, hand skeleton, Worker."""
import threading

import cv2
import numpy as np
import pytest

from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_shared import hand
from bikvil_shared.camera import PinholeCamera
from bikvil_shared.frames import FrameAssembler, FrameError, assemble
from bikvil_shared.worker import Worker
from helpers import wait_for

CAM = CameraInfo(width=8, height=6, fx=10.0, fy=10.0, cx=4.0, cy=3.0)


def png(a):
    return cv2.imencode(".png", a)[1].tobytes()


def batch(first, n, total=4, cam=CAM, depth_mm=500, demo="d", masks=True, **kw):
    rgb = [png(np.full((cam.height, cam.width, 3), 10 * (first + i), np.uint8)) for i in range(n)]
    d = np.full((cam.height, cam.width), depth_mm, np.uint16)
    d[0, 0] = 0                                                      # one missing depth pixel
    m = np.zeros((cam.height, cam.width), np.uint8)
    m[2:4, 2:4] = 1
    return FrameBatch(task="t", demo=demo, first=first, total=total, fps=10.0, camera=cam, objects=["cup"],
                      rgb=rgb, depth=[png(d)] * n, masks=[png(m)] * n if masks else [], **kw)


def test_batches_in_any_order_then_decoded():
    asm = FrameAssembler()
    assert not asm.add(batch(2, 2)).complete and asm.pending() == [("t", "d")]
    assert len(asm.add(batch(0, 1)).rgb) == 3
    buf = asm.add(batch(1, 1))
    assert buf.complete and asm.pending() == []
    f = buf.decode()
    assert f.rgb.shape == (4, 6, 8, 3) and f.rgb[3, 0, 0, 0] == 30 and f.masks.shape == (4, 6, 8)
    assert np.isnan(f.depth[:, 0, 0]).all() and np.allclose(f.depth[:, 1, 1], 0.5)   # 0 → NaN, units → metres
    assert f.camera.K[0, 2] == 4.0


def test_changed_camera_starts_over_and_bad_images_are_named():
    asm = FrameAssembler()
    asm.add(batch(0, 2))
    other = CameraInfo(width=8, height=6, fx=12.0, fy=12.0, cx=4.0, cy=3.0)
    assert not asm.add(batch(2, 2, cam=other)).complete            # re-sent with another camera: start over
    buf = asm.add(batch(0, 2, cam=other))
    assert buf.complete and buf.restarts == 1 and buf.decode().camera.fx == 12.0
    assert assemble([batch(0, 2), batch(2, 2)]).T == 4
    with pytest.raises(FrameError, match="2 of 4 frames"):
        assemble([batch(0, 2)])
    bad = batch(0, 4)
    bad.rgb[2] = b"junk"
    with pytest.raises(FrameError, match=r"demo t/d frame 2: rgb is not a decodable"):
        asm.add(bad).decode()
    big = CameraInfo(width=9, height=6, fx=10.0, fy=10.0, cx=4.0, cy=3.0)
    wrong = batch(0, 4, cam=big)
    wrong.depth[1] = batch(0, 1).depth[0]
    with pytest.raises(FrameError, match=r"frame 1: depth is 8x6 but the camera says 9x6"):
        asm.add(wrong).decode()
    with pytest.raises(FrameError, match="more than the limit"):
        FrameAssembler(max_frames=3).add(batch(0, 1))


def test_pending_limit_drops_the_oldest():
    asm = FrameAssembler(max_pending=2)
    for d in ("a", "b", "c"):
        asm.add(batch(0, 1, demo=d))
    assert asm.pending() == [("t", "b"), ("t", "c")] and asm.dropped == [("t", "a")]


def test_camera_projects_and_backprojects():
    cam = PinholeCamera.from_info(CAM)
    X = np.array([[0.1, -0.05, 0.5], [0.0, 0.0, 2.0]])
    uv = cam.project(X)
    np.testing.assert_allclose(cam.backproject(uv, X[:, 2]), X, atol=1e-12)
    assert np.isnan(cam.project([[0, 0, -1.0]])).all()
    with pytest.raises(ValueError, match="positive"):
        PinholeCamera(0, 6, 1.0, 1.0, 0.0, 0.0)


def test_hand_skeleton():
    assert hand.N_JOINTS == 21 and hand.JOINT_NAMES[hand.MIDDLE_MCP] == "middle_mcp"
    assert all(hand.PARENT[c[i + 1]] == c[i] for c in hand.CHAINS for i in range(len(c) - 1))


def test_worker_runs_jobs_in_order_and_survives_errors():
    done, errors = [], []

    def handle(job):
        if job == "bad":
            raise ValueError("cannot")
        done.append(job)

    w = Worker("unit", handle, on_error=lambda job, e: errors.append((job, str(e)))).start()
    for j in (1, "bad", 2, 3):
        w.put(j)
    assert wait_for(lambda: w.pending() == 0, 10)
    assert done == [1, 2, 3] and errors == [("bad", "cannot")]
    w.stop()
    assert not w.alive


def test_worker_batches_a_burst():
    got, gate = [], threading.Event()
    w = Worker("burst", lambda jobs: (gate.wait(10), got.append(list(jobs))), batch=True, batch_wait=0.2).start()
    w.put(1)
    w.put(2)
    gate.set()
    assert wait_for(lambda: w.pending() == 0, 10)
    assert sum(got, []) == [1, 2]
    w.stop()


def test_worker_with_a_key_queues_a_job_once_while_it_waits_or_runs():
    started, gate, done = threading.Event(), threading.Event(), []

    def handle(job):
        started.set()
        gate.wait(10)
        done.append(job)

    w = Worker("keyed", handle, key=lambda job: job[0]).start()
    assert w.put(("d0", 1))
    assert started.wait(10)                       # d0 is in hand
    assert not w.put(("d0", 2))                   # the same demo again: not queued
    assert w.put(("d1", 1)) and not w.put(("d1", 2))   # another demo once, then it waits: not queued again
    gate.set()
    assert wait_for(lambda: w.pending() == 0, 10)
    assert done == [("d0", 1), ("d1", 1)]
    assert w.put(("d0", 3))                       # finished: the same key is new work again
    assert wait_for(lambda: w.pending() == 0, 10) and done[-1] == ("d0", 3)
    w.stop()


def test_worker_threads_run_jobs_side_by_side():
    import threading

    import pytest
    from bikvil_shared.worker import Worker

    both = threading.Barrier(2, timeout=10)       # passes only when two jobs are in hand at once
    ran = []
    w = Worker("pair", lambda job: (both.wait(), ran.append(job)), threads=2, key=lambda j: j).start()
    assert w.put("a") and w.put("b")
    assert wait_for(lambda: w.done == 2, timeout=15) and sorted(ran) == ["a", "b"]
    w.stop()
    assert not w.alive
    with pytest.raises(ValueError, match="threads"):
        Worker("bad", print, threads=0)
