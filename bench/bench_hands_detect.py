"""How often MediaPipe finds the hands while they HOLD an object in rendered synthetic demos, and how well.

Run with the HANDPOSE environment's python (mediapipe, numpy<2; started from the main environment, as by
``make bench``, it re-runs itself there); it renders the demos with the MAIN environment (open3d) in a
subprocess first:

    .venv-handpose/bin/python bench/bench_hands_detect.py [--tasks T1,T2] [--demos N] [--seeds 0,1]
                            [--sizes 640x480,320x240] [--cache DIR] [--plain] [--no-masks] [--set NAME=VALUE ...]

Per task and image size it prints the share of held-hand frames (frames inside a ground-truth grasp interval)
where the hand was found (after handedness assignment, lifting and short-gap filling; ``held_detected`` counts
only frames the detector itself found), per hand and overall, and the median 2-D
(pixels, projected joints) and 3-D (mm) keypoint errors over the held frames found, and the 3-D error of
joint 9 (middle MCP, the joint the learner's grasp detection uses). ``--cache DIR`` keeps the
renders (re-used when present); ``--plain`` turns the detector's crop re-detection off for comparison;
``--no-masks`` lifts without the renderer's object masks (as on the mask-free path); ``--set`` overrides a
handpose setting (as ``BIKVIL_HANDPOSE_<NAME>`` would). It also prints ``visible_found``: the share of frames
where the renderer shows a hand (more than 50 hand-mask pixels) in which it was found, and the 3-D error
split by where a row came from: ``detected`` (the detector), ``tracked`` (optical flow through detector
misses) and ``filled`` (gap interpolation, score 0).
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


VISIBLE_PX = 50   # a hand is visible in a frame with more hand-mask pixels than this (as bench_perception)


def cache_name(task: str, seed: int, i: int) -> str:
    return f"{task}_{i}.npz" if seed == 0 else f"{task}_s{seed}_{i}.npz"


def render(out: Path, tasks: list[str], demos: int, seeds: list[int]) -> None:
    """(MAIN environment) Render demos 0..demos-1 of each task and seed at 640×480 into ``out``."""
    from bikvil_synth.bundle_writer import truth_arrays
    from bikvil_synth.render import render_demo
    from bikvil_synth.world import generate_one

    for task, seed, i in ((t, sd, i) for t in tasks for sd in seeds for i in range(demos)):
            path = out / cache_name(task, seed, i)
            if path.exists():
                continue
            sd = generate_one(task, i, seed=seed)
            rgb, depth, mask, hmask = [], [], [], []
            for fr in render_demo(sd, 640, 480, with_flow=False):
                rgb.append(fr.rgb)
                depth.append(np.clip(np.rint(np.nan_to_num(fr.depth, nan=0.0) * 1000), 0, 65535).astype(np.uint16))
                mask.append(fr.mask)
                hmask.append(fr.hand_mask)
            tr = truth_arrays(sd, 640, 480)
            held = {}
            for h in sd.hands:
                b = np.zeros(sd.T, bool)
                for t0, t1, _o in sd.grasps.get(h, []):
                    b[t0:min(t1, sd.T)] = True
                held[f"held/{h}"] = b
            np.savez_compressed(path, rgb=np.stack(rgb), depth=np.stack(depth), mask=np.stack(mask), K=tr["K"],
                                hand_mask=np.stack(hmask),
                                fps=np.array(sd.fps), **held,
                                **{k: v for k, v in tr.items() if k.startswith("hands_cam/")})
            print(f"rendered {path.name} ({sd.T} frames)", file=sys.stderr)


def project(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * X[..., 0] / X[..., 2] + K[0, 2], K[1, 1] * X[..., 1] / X[..., 2] + K[1, 2]], -1)


def evaluate(path: Path, size: tuple[int, int], settings, use_masks: bool = True) -> dict:
    """Run the handpose core on one rendered demo at ``size``; per-hand held/visible frames found and errors."""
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
    res = estimate_demo(list(rgb), depth_m, cam, settings, masks=list(mask) if use_masks else None, hands=hands,
                        where=path.stem)
    ids = {"left_hand": 1, "right_hand": 2}
    hm = z["hand_mask"] if "hand_mask" in z.files else None
    out = {}
    for h in hands:
        held = z[f"held/{h}"]
        gt = z[f"hands_cam/{h}"].astype(np.float64)
        J = res.hands.get(h, np.full_like(gt, np.nan)).astype(np.float64)
        sc = res.score.get(h, np.zeros(len(held)))
        fin = np.isfinite(J).all(axis=(1, 2))
        ok = fin & held
        tr = res.tracked.get(h, np.zeros(len(held), bool))
        seen = (sc > 0) & ok & ~tr   # found by the detector, not tracked or gap-filled
        e3 = np.linalg.norm(J[ok] - gt[ok], axis=2).ravel() * 1000
        e2 = np.linalg.norm(project(J[ok], K) - project(gt[ok], K), axis=2).ravel()
        e9 = np.linalg.norm(J[ok, 9] - gt[ok, 9], axis=1) * 1000   # the middle MCP: the learner's grasp joint
        vis = ((hm == ids[h]).reshape(len(hm), -1).sum(axis=1) > VISIBLE_PX) if hm is not None else held
        per_row = np.full(len(held), np.nan)
        per_row[fin] = np.median(np.linalg.norm(J[fin] - gt[fin], axis=2), axis=1) * 1000
        src = {"detected": fin & (sc > 0) & ~tr, "tracked": fin & tr, "filled": fin & (sc == 0)}
        out[h] = dict(held=int(held.sum()), found=int(ok.sum()), detected=int(seen.sum()), e3=e3.tolist(),
                      e2=e2.tolist(), e9=e9.tolist(), visible=int(vis.sum()), vis_found=int((vis & fin).sum()),
                      **{f"rows_{k}": per_row[m & vis].tolist() for k, m in src.items()})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=DEFAULT_TASKS)
    ap.add_argument("--demos", type=int, default=1)
    ap.add_argument("--sizes", default="640x480,320x240")
    ap.add_argument("--cache", default=None, help="directory for the renders (kept; re-used when present)")
    ap.add_argument("--seeds", default="0", help="world seeds (demos 0..N-1 of each)")
    ap.add_argument("--plain", action="store_true", help="detector without crop re-detection")
    ap.add_argument("--no-masks", action="store_true", help="lift without the renderer's object masks")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a handpose setting")
    ap.add_argument("--render-only", default=None, help=argparse.SUPPRESS)  # (MAIN env) render into this dir
    a = ap.parse_args()
    tasks = [t for t in a.tasks.split(",") if t]
    seeds = [int(x) for x in a.seeds.split(",") if x]
    if a.render_only:
        render(Path(a.render_only), tasks, a.demos, seeds)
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
                    str(a.demos), "--seeds", a.seeds], check=True)
    print(f"render_time: {time.perf_counter() - t0:.1f} s")
    env = {f"BIKVIL_HANDPOSE_{kv.split('=', 1)[0].upper()}": kv.split("=", 1)[1] for kv in a.set}
    if a.plain:
        env["BIKVIL_HANDPOSE_ROI_REDETECT"] = "false"
    s = HandposeSettings.from_env(env)
    for size in a.sizes.split(","):
        W, H = (int(v) for v in size.split("x"))
        all_held = all_found = all_vis = all_vis_found = 0
        worst = worst_vis = 1.0
        for task in tasks:
            agg: dict[str, dict] = {}
            for seed, i in ((sd, i) for sd in seeds for i in range(a.demos)):
                for h, r in evaluate(cache / cache_name(task, seed, i), (W, H), s, not a.no_masks).items():
                    g = agg.setdefault(h, {k: 0 if isinstance(v, int) else [] for k, v in r.items()})
                    for k in g:
                        g[k] += r[k]
                    print(f"  {task} seed {seed} demo {i} {h}: visible found {r['vis_found']}/{r['visible']}, "
                          f"held found {r['found']}/{r['held']}", flush=True)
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
            vis = sum(g["visible"] for g in agg.values())
            vf = sum(g["vis_found"] for g in agg.values())
            worst_vis = min(worst_vis, vf / max(vis, 1))
            all_vis, all_vis_found = all_vis + vis, all_vis_found + vf
            print(f"visible_found_{task}_{W}x{H}: {100 * vf / max(vis, 1):.1f} % ({vf}/{vis})")
            for k in ("detected", "tracked", "filled"):
                r = np.concatenate([g[f"rows_{k}"] for g in agg.values()] + [[]])
                print(f"visible_err3d_{k}_{task}_{W}x{H}: {np.median(r) if r.size else float('nan'):.1f} mm "
                      f"(median over {r.size} rows of each row's median joint error; "
                      f"p90 {np.percentile(r, 90) if r.size else float('nan'):.1f} mm)")
        print(f"held_found_all_{W}x{H}: {100 * all_found / max(all_held, 1):.1f} %")
        print(f"held_found_worst_task_{W}x{H}: {100 * worst:.1f} %")
        print(f"visible_found_all_{W}x{H}: {100 * all_vis_found / max(all_vis, 1):.1f} %")
        print(f"visible_found_worst_task_{W}x{H}: {100 * worst_vis:.1f} %")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
