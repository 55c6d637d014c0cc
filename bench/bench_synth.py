"""Rendering a 6-demo pour_water set into demo bundles on the CPU (target: under 2 minutes).

Run: .venv/bin/python bench/bench_synth.py [--demos 6] [--width 640 --height 480] [--fmt dir|zip]
     [--out DIR] [--docs-images docs/images]
Prints ``name: value unit`` lines. Every bundle is re-opened and its frames decoded as a check. With
``--docs-images`` it also writes one RGB frame and its colourised depth as PNGs (the pictures in docs/bundle.md).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bikvil_shared.bundle import open_bundle
from bikvil_synth.bundle_writer import write_bundle
from bikvil_synth.world import generate


def colourise_depth(depth: np.ndarray) -> np.ndarray:
    """Depth (metres, NaN unknown) → RGB uint8 with a turbo colour map (near = red, far = blue), black unknown."""
    import cv2
    ok = np.isfinite(depth)
    lo, hi = np.percentile(depth[ok], [1, 99]) if ok.any() else (0.0, 1.0)
    x = np.clip((np.nan_to_num(depth, nan=hi) - lo) / max(hi - lo, 1e-6), 0, 1)
    bgr = cv2.applyColorMap(((1 - x) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    bgr[~ok] = 0
    return bgr[:, :, ::-1]


def docs_images(bundle: Path, out: Path) -> None:
    import cv2
    out.mkdir(parents=True, exist_ok=True)
    with open_bundle(bundle) as b:
        start, end = b.meta.segment
        i, rgb, depth, _mask = next(b.frames((start + end) // 2, (start + end) // 2 + 1))
    cv2.imwrite(str(out / "synth_rgb.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(out / "synth_depth.png"), colourise_depth(depth)[:, :, ::-1])
    print(f"docs_images: {out}/synth_rgb.png {out}/synth_depth.png (frame {i} of {b.meta.demo})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--fmt", default="dir", choices=["dir", "zip"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="keep the bundles here (default: a temp dir)")
    ap.add_argument("--docs-images", type=Path, default=None)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or Path(tmp)
        t0 = time.perf_counter()
        demos = generate("pour_water", a.demos, seed=a.seed)
        t1 = time.perf_counter()
        paths = [write_bundle(sd, out, fmt=a.fmt, width=a.width, height=a.height, video=True) for sd in demos]
        t2 = time.perf_counter()
        frames = 0
        for p in paths:
            with open_bundle(p) as b:
                frames += sum(1 for _ in b.frames())
        t3 = time.perf_counter()
        size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        print(f"pour_water_demos: {len(demos)} demos")
        print(f"pour_water_frames: {frames} frames at {a.width}x{a.height}")
        print(f"pour_water_generate: {t1 - t0:.2f} s")
        print(f"pour_water_render_and_write: {t2 - t1:.2f} s")
        print(f"pour_water_total: {t2 - t0:.2f} s (target < 120 s)")
        print(f"render_per_frame: {1000 * (t2 - t1) / max(frames, 1):.1f} ms")
        print(f"bundle_read_all_frames: {t3 - t2:.2f} s")
        print(f"output_size: {size / 1e6:.1f} MB (bundles + truth)")
        if a.docs_images:
            docs_images(paths[0], a.docs_images)


if __name__ == "__main__":
    main()
