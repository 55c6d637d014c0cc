"""How often MediaPipe finds the hands while they HOLD an object in rendered synthetic demos, and how well.

Run with the HANDPOSE environment's python (mediapipe, numpy<2; started from the main environment, as by
``make bench``, it re-runs itself there); it renders the demos with the MAIN environment (open3d) in a
subprocess first:

    .venv-handpose/bin/python bench/bench_hands_detect.py [--tasks T1,T2] [--demos N] [--sizes 640x480,320x240]
                                                        [--cache DIR] [--plain]

Per task and image size it prints the share of held-hand frames (frames inside a ground-truth grasp interval)
where the hand was found (after handedness assignment, lifting and short-gap filling; ``held_detected`` counts
only frames the detector itself found), per hand and overall, and the median 2-D
(pixels, projected joints) and 3-D (mm) keypoint errors over the held frames found, and the 3-D error of
joint 9 (middle MCP, the joint the learner's grasp detection uses). ``--cache DIR`` keeps the
renders (re-used when present); ``--plain`` turns the detector's crop re-detection off for comparison.
Smaller sizes are the 640×480 render downscaled (INTER_AREA), as a camera at that resolution would see it.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAIN_PY = ROOT / ".venv" / "bin" / "python"
HANDPOSE_PY = ROOT / ".venv-handpose" / "bin" / "python"
DEFAULT_TASKS = "pour_water,place_spoon_1,clean_table,place_serving_tray"


def render(out: Path, tasks: list[str], demos: int) -> None:
    """(MAIN environment) Render demos 0..demos-1 of each task at 640×480 into ``out/<task>_<i>.npz``."""
    from bikvil_synth.bundle_writer import truth_arrays
    from bikvil_synth.render import render_demo
    from bikvil_synth.world import generate_one

    for task in tasks:
        for i in range(demos):
            path = out / f"{task}_{i}.npz"
            if path.exists():
                continue
            sd = generate_one(task, i, seed=0)
            rgb, depth, mask = [], [], []
            for fr in render_demo(sd, 640, 480, with_flow=False):
                rgb.append(fr.rgb)
                depth.append(np.clip(np.rint(np.nan_to_num(fr.depth, nan=0.0) * 1000), 0, 65535).astype(np.uint16))
                mask.append(fr.mask)
            tr = truth_arrays(sd, 640, 480)
            held = {}
            for h in sd.hands:
                b = np.zeros(sd.T, bool)
                for t0, t1, _o in sd.grasps.get(h, []):
                    b[t0:min(t1, sd.T)] = True
                held[f"held/{h}"] = b
            np.savez_compressed(path, rgb=np.stack(rgb), depth=np.stack(depth), mask=np.stack(mask), K=tr["K"],
                                fps=np.array(sd.fps), **held,
                                **{k: v for k, v in tr.items() if k.startswith("hands_cam/")})
            print(f"rendered {path.name} ({sd.T} frames)", file=sys.stderr)


def project(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * X[..., 0] / X[..., 2] + K[0, 2], K[1, 1] * X[..., 1] / X[..., 2] + K[1, 2]], -1)


def evaluate(path: Path, size: tuple[int, int], settings) -> dict:
    """Run the handpose core on one rendered demo at ``size``; per-hand held frames found and errors."""
    import cv2
    from bikvil_handpose.core import Intrinsics, estimate_demo

    z = np.load(path)
    W, H = size
    f = W / 640.0
    K = z["K"].copy()
    K[:2] *= f
    K[0, 2], K[1, 2] = (z["K"][0, 2] + 0.5) * f - 0.5, (z["K"][1, 2] + 0.5) * f - 0.5
    rgb, depth, mask = z["rgb"], z["depth"], z["mask"]
    if W != 640:
        rgb = [cv2.resize(r, (W, H), interpolation=cv2.INTER_AREA) for r in rgb]
        depth = [cv2.resize(d, (W, H), interpolation=cv2.INTER_NEAREST) for d in depth]
        mask = [cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST) for m in mask]
    depth_m = [np.where(d > 0, d.astype(np.float64) / 1000.0, np.nan) for d in depth]
    hands = sorted(k.split("/", 1)[1] for k in z.files if k.startswith("held/"))
    cam = Intrinsics(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    res = estimate_demo(list(rgb), depth_m, cam, settings, masks=list(mask), hands=hands, where=path.stem)
    out = {}
    for h in hands:
        held = z[f"held/{h}"]
        gt = z[f"hands_cam/{h}"].astype(np.float64)
        J = res.hands.get(h, np.full_like(gt, np.nan)).astype(np.float64)
        ok = np.isfinite(J).all(axis=(1, 2)) & held
        seen = (res.score.get(h, np.zeros(len(held))) > 0) & ok   # found by the detector, not gap-filled
        e3 = np.linalg.norm(J[ok] - gt[ok], axis=2).ravel() * 1000
        e2 = np.linalg.norm(project(J[ok], K) - project(gt[ok], K), axis=2).ravel()
        e9 = np.linalg.norm(J[ok, 9] - gt[ok, 9], axis=1) * 1000   # the middle MCP: the learner's grasp joint
        out[h] = dict(held=int(held.sum()), found=int(ok.sum()), detected=int(seen.sum()), e3=e3.tolist(), e2=e2.tolist(), e9=e9.tolist())
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=DEFAULT_TASKS)
    ap.add_argument("--demos", type=int, default=1)
    ap.add_argument("--sizes", default="640x480,320x240")
    ap.add_argument("--cache", default=None, help="directory for the renders (kept; re-used when present)")
    ap.add_argument("--plain", action="store_true", help="detector without crop re-detection")
    ap.add_argument("--render-only", default=None, help=argparse.SUPPRESS)  # (MAIN env) render into this dir
    a = ap.parse_args()
    tasks = [t for t in a.tasks.split(",") if t]
    if a.render_only:
        render(Path(a.render_only), tasks, a.demos)
        return 0
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        if HANDPOSE_PY.exists() and Path(sys.prefix).resolve() != HANDPOSE_PY.parents[1].resolve():
            # started from the main environment (``make bench``): run in the handpose environment instead
            return subprocess.run([str(HANDPOSE_PY), __file__, *sys.argv[1:]]).returncode
        print("bench_hands_detect: mediapipe is missing; run with .venv-handpose/bin/python", file=sys.stderr)
        return 2
    from bikvil_handpose.settings import HandposeSettings

    tmp = None
    if a.cache:
        cache = Path(a.cache)
        cache.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="bench_hands_")
        cache = Path(tmp.name)
    t0 = time.perf_counter()
    subprocess.run([str(MAIN_PY), __file__, "--render-only", str(cache), "--tasks", a.tasks, "--demos",
                    str(a.demos)], check=True)
    print(f"render_time: {time.perf_counter() - t0:.1f} s")
    s = HandposeSettings(roi_redetect=not a.plain)
    for size in a.sizes.split(","):
        W, H = (int(v) for v in size.split("x"))
        all_held = all_found = 0
        worst = 1.0
        for task in tasks:
            agg: dict[str, dict] = {}
            for i in range(a.demos):
                for h, r in evaluate(cache / f"{task}_{i}.npz", (W, H), s).items():
                    g = agg.setdefault(h, dict(held=0, found=0, detected=0, e3=[], e2=[], e9=[]))
                    for k in g:
                        g[k] += r[k]
            held = sum(g["held"] for g in agg.values())
            found = sum(g["found"] for g in agg.values())
            detected = sum(g["detected"] for g in agg.values())
            e3 = np.concatenate([g["e3"] for g in agg.values()] + [[]])
            e2 = np.concatenate([g["e2"] for g in agg.values()] + [[]])
            e9 = np.concatenate([g["e9"] for g in agg.values()] + [[]])
            per = " ".join(f"{h.split('_')[0]}={100 * g['found'] / max(g['held'], 1):.0f}% "
                           f"{np.median(g['e2']) if g['e2'] else float('nan'):.1f}px "
                           f"{np.median(g['e3']) if g['e3'] else float('nan'):.0f}mm" for h, g in agg.items())
            rate = found / max(held, 1)
            worst = min(worst, rate)
            all_held, all_found = all_held + held, all_found + found
            print(f"held_found_{task}_{W}x{H}: {100 * rate:.1f} % ({found}/{held}; {per})")
            print(f"held_detected_{task}_{W}x{H}: {100 * detected / max(held, 1):.1f} % (without gap filling)")
            print(f"held_err2d_{task}_{W}x{H}: {np.median(e2) if e2.size else float('nan'):.1f} px")
            print(f"held_err3d_{task}_{W}x{H}: {np.median(e3) if e3.size else float('nan'):.1f} mm")
            print(f"held_err3d_joint9_{task}_{W}x{H}: {np.median(e9) if e9.size else float('nan'):.1f} mm")
        print(f"held_found_all_{W}x{H}: {100 * all_found / max(all_held, 1):.1f} %")
        print(f"held_found_worst_task_{W}x{H}: {100 * worst:.1f} %")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
