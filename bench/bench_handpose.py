"""Handpose frames per second at 640×480 (MediaPipe Hands + depth lifting) and 3-D keypoint error.

Run with the HANDPOSE environment's python (mediapipe, numpy<2):

    .venv-handpose/bin/python bench/bench_handpose.py [REPEATS]

``make bench`` (bench/run.py) does that. Input: the rendered place-spoon fixture of tests/handpose/data (16
frames 640×480 with ground truth), played ``REPEATS`` times as one video. Figures: detection + lifting fps,
detection alone, lifting alone, and the median 3-D error of the hands found.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "handpose" / "data"

try:
    import mediapipe  # noqa: F401
except ImportError:
    print("bench_handpose: mediapipe is missing; run with the handpose environment:\n"
          "  .venv-handpose/bin/python bench/bench_handpose.py", file=sys.stderr)
    sys.exit(2)

import numpy as np  # noqa: E402

from bikvil_proto import decode  # noqa: E402
from bikvil_proto.perception import FrameBatch  # noqa: E402
from bikvil_handpose.core import estimate_demo  # noqa: E402
from bikvil_handpose.detect import HandDetector  # noqa: E402
from bikvil_shared.frames import assemble  # noqa: E402
from bikvil_handpose.lift import lift_hand  # noqa: E402
from bikvil_handpose.settings import HandposeSettings  # noqa: E402


def main() -> int:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    print(f"bench_handpose: python {sys.executable} (handpose environment), mediapipe {mediapipe.__version__}")
    fb = decode((DATA / "place_spoon_1.frames.msgpack").read_bytes(), FrameBatch)
    with np.load(DATA / "place_spoon_1.truth.npz") as z:
        truth = {k: z[k] for k in z.files}
    f = assemble([fb])
    rgb, depth, masks, cam = list(f.rgb), list(f.depth), None if f.masks is None else list(f.masks), f.camera
    s = HandposeSettings()
    n = len(rgb) * repeats
    t0 = time.perf_counter()
    warm = HandDetector(s)
    t_init = time.perf_counter() - t0
    warm.detect(rgb[0])  # the first inference sets MediaPipe's graph up
    t0 = time.perf_counter()
    res = estimate_demo(rgb * repeats, depth * repeats, cam, s, masks=masks * repeats, hands=fb.hands, detector=warm)
    t_all = time.perf_counter() - t0
    warm.close()
    plain_s = HandposeSettings(roi_redetect=False)
    plain = HandDetector(plain_s)
    plain.detect(rgb[0])
    t0 = time.perf_counter()
    estimate_demo(rgb * repeats, depth * repeats, cam, plain_s, masks=masks * repeats, hands=fb.hands, detector=plain)
    t_plain = time.perf_counter() - t0
    plain.close()
    det = HandDetector(s)
    det.detect(rgb[0])
    t0 = time.perf_counter()
    dets = [det.detect(r) for r in rgb * repeats]
    t_det = time.perf_counter() - t0
    det.close()
    found = [(d, depth[i % len(rgb)], masks[i % len(rgb)]) for i, ds in enumerate(dets) for d in ds]
    t0 = time.perf_counter()
    for d, dep, m in found:
        lift_hand(d.uv, d.world, dep, cam.fx, cam.fy, cam.cx, cam.cy, s, m)
    t_lift = (time.perf_counter() - t0) / max(len(found), 1)
    errs = []
    for h, J in res.hands.items():
        gt = np.tile(truth[f"hands_cam/{h}"], (repeats, 1, 1))
        errs.append(np.linalg.norm(J - gt, axis=2).ravel())
    e = np.concatenate(errs) if errs else np.array([np.nan])
    seen = {h: int(np.isfinite(J).all(axis=(1, 2)).sum()) for h, J in res.hands.items()}
    print(f"handpose_fps_640x480: {n / t_all:.1f} frames/s (detect + track + lift, {n} frames)")
    print(f"handpose_fps_640x480_without_crop_redetection: {n / t_plain:.1f} frames/s")
    print(f"handpose_detector_start: {t_init * 1000:.0f} ms (once per demo)")
    print(f"handpose_detect_fps_640x480: {n / t_det:.1f} frames/s (MediaPipe Hands alone)")
    print(f"handpose_lift_time: {t_lift * 1000:.2f} ms per hand")
    print(f"handpose_frames_with_hand: {sum(seen.values())} of {n} ({seen})")
    print(f"handpose_median_3d_error: {np.nanmedian(e) * 1000:.1f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
