"""Cross-demo registration without descriptors: rotation error of the first demo's points registered onto each
later demo (table-frame axis alignment, ``bikvil_tracking.register``) against plain ICP, by ground truth.

Run: .venv/bin/python bench/bench_register.py [--tasks pour_water,place_spoon_1] [--demos 6] [--width 640 --height 480]

Renders the demos as the main job does (seed 0), takes each object's masked depth in frame 0 of demo 0 (300
random pixels, like the canonical points) and registers it onto the same object's masked depth in frame 0 of
every other demo; the error is the angle between the found rotation and the true one (P_k P_0⁻¹ of the object's
camera-frame poses; the instances differ in shape, so only the rotation is compared). Prints ``name: value``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default="pour_water,place_spoon_1")
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    a = ap.parse_args()
    from bikvil_cli.pipeline import make_bundles
    from bikvil_tracking.bundle_input import frames_from_bundle
    from bikvil_tracking.lift import icp, masked_cloud
    from bikvil_tracking.pipeline import frame0_up
    from bikvil_tracking.register import register
    from bikvil_tracking.settings import TrackingSettings

    s = TrackingSettings()
    for task in a.tasks.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            paths = make_bundles(task, a.demos, 0, Path(tmp), a.width, a.height)
            frames, poses = [], []
            for p in paths:
                with np.load(p.with_name(p.name.split(".")[0] + ".truth.npz")) as z:
                    seg0 = int(z["segment"][0])
                    poses.append({k.split("/", 1)[1]: z[k][seg0] for k in z.files if k.startswith("poses_cam/")})
                f = frames_from_bundle(p, seg0, seg0 + 1)
                frames.append((f, frame0_up(f, f.masks[0], s)))

        def cloud(f, i):  # every masked depth pixel of frame 0
            return masked_cloud(f.depth[0], f.masks[0] == i, f.K, s.lift, max_points=f.depth[0].size)

        f0, up0 = frames[0]
        for i, obj in enumerate(f0.objects, start=1):
            src = cloud(f0, i)
            src = src[np.random.default_rng(0).choice(len(src), min(len(src), s.don.n_points), replace=False)]
            new, old = [], []
            for (f, up), P in zip(frames[1:], poses[1:]):
                dst = cloud(f, i)
                R_true = P[obj][:3, :3] @ poses[0][obj][:3, :3].T
                new.append(_angle_deg(register(src, up0, dst, up, s.lift, s.don)[0] @ R_true.T))
                old.append(_angle_deg(icp(src, dst, s.lift)[0] @ R_true.T))
            print(f"{task}/{obj} rotation error, table-axis registration: median {np.median(new):.1f} deg, "
                  f"max {np.max(new):.1f} deg")
            print(f"{task}/{obj} rotation error, plain ICP: median {np.median(old):.1f} deg, max {np.max(old):.1f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
