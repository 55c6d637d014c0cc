"""Tracking benchmarks: frames per second at 640×480 (DIS flow + checks + 3-D lifting), descriptor training time
and held-out match accuracy on the synthetic multi-view renders. Prints ``name: value unit`` lines.

    .venv/bin/python bench/bench_tracking.py [--frames 30] [--category cup,spoon,plate,kettle] [--epochs 60]
                                             [--size 160x120] [--threads 1] [--no-flow]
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


def bench_don(category: str, instances: int, views: int, epochs: int, size: tuple[int, int], threads: int) -> None:
    """Train on ``instances`` × ``views`` renders (seed 0); report held-out views of those instances (the split of
    TrainSettings.held_out) and 2 held-out instances × 4 views (render seed 1, never trained on)."""
    try:
        from bikvil_synth.multiview import ViewSettings, render_views
    except ImportError as e:
        print(f"# skipped DON bench: bikvil_synth.multiview unavailable ({e})")
        return
    from bikvil_tracking.don.train import TrainSettings, evaluate, train
    from bikvil_tracking.don.views import load_category

    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryDirectory() as d2:
        t0 = time.perf_counter()
        vset = ViewSettings(width=size[0], height=size[1])
        render_views(category, instances, views, d, seed=0, settings=vset)
        render_views(category, 2, 4, d2, seed=1, settings=vset)
        print(f"don_render_views_{category}: {time.perf_counter() - t0:.1f} s")
        vs = load_category(Path(d), category)
        s = TrainSettings(epochs=epochs, threads=threads)
        m = train(vs, category, s)
        new = evaluate(m, load_category(Path(d2), category), s)
        mt = m.metrics
        print(f"don_train_time_{category}: {mt['train_seconds']:.1f} s")
        print(f"don_views_{category}: {len(vs)} views ({instances} instances, {size[0]}x{size[1]}, {epochs} epochs "
              f"x {s.steps_per_epoch} steps, crop {s.crop_size})")
        print(f"don_loss_{category}: {mt['loss_history'][0]:.4f} -> {mt['final_loss']:.4f} (first -> last epoch)")
        print(f"don_match_accuracy_{category}: {mt.get('test_match_accuracy', float('nan')):.3f} fraction "
              f"(held-out views, within {1000 * s.accuracy_radius_m:.0f} mm)")
        print(f"don_match_median_error_{category}: {1000 * mt.get('test_median_error_m', float('nan')):.1f} mm "
              "(held-out views)")
        print(f"don_match_accuracy_new_instances_{category}: {new['match_accuracy']:.3f} fraction")
        print(f"don_match_median_error_new_instances_{category}: {1000 * new['median_error_m']:.1f} mm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--category", default="cup,spoon,plate,kettle", help="comma-separated DON categories")
    ap.add_argument("--instances", type=int, default=4)
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--size", default="160x120", help="multi-view render size WxH")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads for DON training")
    ap.add_argument("--no-flow", action="store_true", help="only the DON figures")
    a = ap.parse_args()
    if not a.no_flow:
        bench_tracking(a.frames)
    w, h = (int(x) for x in a.size.split("x"))
    for cat in a.category.split(","):
        bench_don(cat.strip(), a.instances, a.views, a.epochs, (w, h), a.threads)


if __name__ == "__main__":
    main()
