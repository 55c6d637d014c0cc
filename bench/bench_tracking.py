"""Tracking benchmarks: frames per second at 640×480 (DIS flow + checks + 3-D lifting), descriptor training time
and held-out match accuracy on the synthetic multi-view renders. Prints ``name: value unit`` lines.

    .venv/bin/python bench/bench_tracking.py [--frames 30] [--category cup] [--epochs 20]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo
from bikvil_tracking.flow import DISFlow
from bikvil_tracking.frames import DemoFrames
from bikvil_tracking.pipeline import track_demo
from bikvil_tracking.settings import TrackingSettings


def moving_cards(T: int, W: int = 640, H: int = 480) -> DemoFrames:
    """Two textured cards translating over a textured table (image-space warps), with depth and masks."""
    rng = np.random.default_rng(0)
    table = cv2.GaussianBlur(rng.integers(0, 255, (H, W, 3), dtype=np.uint8), (0, 0), 2.0)
    cards = [cv2.GaussianBlur(rng.integers(0, 255, (140, 180, 3), dtype=np.uint8), (0, 0), 1.5) for _ in range(2)]
    rgb = np.zeros((T, H, W, 3), np.uint8)
    depth = np.full((T, H, W), 0.9, np.float32)
    masks = np.zeros((T, H, W), np.uint8)
    for t in range(T):
        img = table.copy()
        for k, (x0, y0, vx, vy) in enumerate([(100, 150, 3.1, 0.7), (380, 200, -1.3, 1.9)]):
            M = np.float32([[1, 0, x0 + vx * t], [0, 1, y0 + vy * t]])
            warped = cv2.warpAffine(cards[k], M, (W, H), flags=cv2.INTER_LINEAR)
            m = cv2.warpAffine(np.ones(cards[k].shape[:2], np.uint8), M, (W, H), flags=cv2.INTER_NEAREST) > 0
            img[m] = warped[m]
            depth[t][m] = 0.8
            masks[t][m] = k + 1
        rgb[t] = img
    cam = CameraInfo(width=W, height=H, fx=600.0, fy=600.0, cx=319.5, cy=239.5)
    return DemoFrames(task="bench", demo="d0", fps=15.0, camera=cam, objects=["a", "b"],
                      categories={"a": "card", "b": "card"}, rgb=rgb, depth=depth, masks=masks)


def bench_tracking(frames: int) -> None:
    f = moving_cards(frames)
    dis = DISFlow()
    t0 = time.perf_counter()
    for t in range(1, f.T):
        dis(f.rgb[t - 1], f.rgb[t])
    flow_s = (time.perf_counter() - t0) / (f.T - 1)
    t0 = time.perf_counter()
    res = track_demo(f, TrackingSettings())
    dt = time.perf_counter() - t0
    print(f"dis_flow_640x480: {1000 * flow_s:.1f} ms")
    print(f"tracking_fps_640x480: {f.T / dt:.2f} frames/s")
    print(f"tracking_points: {sum(p.shape[1] for p in res.tracks.points.values())} points")


def bench_don(category: str, instances: int, views: int, epochs: int, size: tuple[int, int]) -> None:
    try:
        from bikvil_synth.multiview import ViewSettings, render_views
    except ImportError as e:
        print(f"# skipped DON bench: bikvil_synth.multiview unavailable ({e})")
        return
    from bikvil_tracking.don.train import TrainSettings, train
    from bikvil_tracking.don.views import load_category

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        render_views(category, instances, views, d, seed=0, settings=ViewSettings(width=size[0], height=size[1]))
        print(f"don_render_views: {time.perf_counter() - t0:.1f} s")
        vs = load_category(Path(d), category)
        m = train(vs, category, TrainSettings(epochs=epochs))
        print(f"don_train_time_{category}: {m.metrics['train_seconds']:.1f} s")
        print(f"don_views: {len(vs)} views ({instances} instances, {size[0]}x{size[1]}, {epochs} epochs)")
        print(f"don_match_accuracy_{category}: {m.metrics.get('test_match_accuracy', float('nan')):.3f} fraction")
        print(f"don_match_median_error_{category}: {1000 * m.metrics.get('test_median_error_m', float('nan')):.1f} mm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--category", default="cup")
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--views", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--size", default="96x72", help="multi-view render size WxH")
    a = ap.parse_args()
    bench_tracking(a.frames)
    w, h = (int(x) for x in a.size.split("x"))
    bench_don(a.category, a.instances, a.views, a.epochs, (w, h))


if __name__ == "__main__":
    main()
