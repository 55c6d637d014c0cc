"""Perception without ground truth, judged by ground truth: rendered demos tracked WITHOUT their masks.

Run: .venv/bin/python bench/bench_perception.py [--tasks T1,T2] [--seeds 0,1,2,3,4] [--demos 6] [--size 320x240]
                                               [--cache DIR] [--mask-source propagate|cluster|bundle] [--no-hands]
                                               [--no-graph] [--no-hand-prior] [--set FIELD=VALUE ...]
                                               [--save-demos DIR] [--reproduce]

Per task and seed it renders ``--demos`` demos (``bikvil_synth``; cached under ``--cache``, default
/tmp/bikvil-bench-perception), removes the bundle's masks (the renderer's ground truth) and tracks every demo with
the tracking core's defaults (:func:`bikvil_tracking.pipeline.track_demo`), then measures:

- 3-D error of the tracked candidate points: each point's frame-0 position carried by the object's true pose
  against the tracked position, median over all points and frames, and over the frames where a hand holds the
  object (ground-truth grasp intervals) — goal ≤ 5 mm / ≤ 10 mm while held;
- end error: per object and demo the median point error in the demo's last frame (where the learner reads the
  end poses its constraints and masters come from; a frame-wise median hides an object carried off at the end),
  its median over objects × demos, and how many of them end more than ``END_LOST_M`` off ("lost");
- hands found: the handpose core (MediaPipe, in ``.venv-handpose``, run as a subprocess on the same mask-free
  frames) against the frames where the renderer shows a hand (its hand mask) — goal ≥ 95 %;
- graph: the learner's pure ``learn`` on the assembled trajectories (ingest's ``assemble``: tracked objects +
  detected hands) against the model learned from the ground truth of the same demos
  (``bikvil_cli.truthcheck``) — goal equal in ≥ 4 of 5 seeds per task; before it, the learner's grasp-step
  fraction per hand, object and demo (:func:`grasp_fractions`: where a missing grasp comes from);
- with ``--reproduce``, the reproduction from videos: that model reproduced in the seed's new scene perceived
  from ARMAR-6's head camera with the first tracked demo's references (:func:`reproduce_from_videos`), judged
  as in bench/bench_scene.py — goal ≥ 4 of 5 seeds per task (pour_water's tilt needs 8 demos or more: its p2c
  constraint; give it ``--demos 10`` as the main job's pour test does).

Prints ``name: value`` lines and a summary per task. ``--mask-source`` picks the masks for comparison: ``cluster``
(depth re-clustered every frame, the path before mask propagation) or ``bundle`` (the bundle's own masks).
The detected hands' keypoints go to tracking too (its held-object prior, ``bikvil_tracking.held``) unless
``--no-hand-prior``; ``--set masks.held_prior_margin=0.2`` overrides a tracking setting (repeatable);
``--save-demos DIR`` writes every assembled trajectory to ``DIR/<task>_s<seed>/<demo>.npz`` (the learner's
input, to study a graph difference without tracking again: ``bikvil learn`` reads them). Start small (the defaults: 320×240, 2 seeds); the full figures need
``--seeds 0,1,2,3,4`` and take hours on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HANDPOSE_PY = ROOT / ".venv-handpose" / "bin" / "python"
TASKS = "place_spoon_1,pour_water,place_spoon_banana,place_serving_tray"
HAND_IDS = {"left_hand": 1, "right_hand": 2}     # the renderer's hand mask ids
VISIBLE_PX = 50                                  # a hand is visible in a frame with this many hand pixels
END_LOST_M = 0.05                                # an object whose last-frame error exceeds this ended "lost"


def render(task: str, seed: int, demos: int, W: int, H: int, cache: Path) -> list[Path]:
    """Bundle directories of demos 0..demos-1 (rendered once, then taken from the cache)."""
    from bikvil_synth.bundle_writer import write_bundle
    from bikvil_synth.world import demo_name, generate_one

    out = cache / f"{task}_s{seed}_{W}x{H}"
    paths = []
    for i in range(demos):
        p = out / demo_name(i)
        if not (out / f"{demo_name(i)}.truth.npz").exists():
            write_bundle(generate_one(task, i, seed), out, fmt="dir", width=W, height=H, video=False,
                         with_flow=False)
        paths.append(p)
    return paths


def held_frames(sd, obj: str) -> np.ndarray:
    """(T,) bool: a hand holds ``obj`` (ground-truth grasp intervals)."""
    b = np.zeros(sd.T, bool)
    for grasps in sd.grasps.values():
        for t0, t1, o in grasps:
            if o == obj:
                b[t0:t1] = True
    return b


def point_errors(res, f, truth: dict, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Per object (T, P) metres: tracked points against their frame-0 positions moved by the true pose (NaN where
    tracking gives a point no position; the medians leave those out and the per-demo line counts them)."""
    out = {}
    for o in f.objects:
        pose = truth[f"poses_cam/{o}"][idx]
        x0 = res.tracks.points[o].to_numpy()[0].astype(float)     # where tracking put the points in frame 0
        local = (np.linalg.inv(pose[0]) @ np.c_[x0, np.ones(len(x0))].T).T[:, :3]
        gt = np.einsum("tij,pj->tpi", pose[:, :3, :3], local) + pose[:, None, :3, 3]
        out[o] = np.linalg.norm(res.tracks.points[o].to_numpy() - gt, axis=-1)
    return out


def hands_worker(paths: list[str]) -> int:
    """(handpose environment) Hands of each bundle, without its masks, into ``<bundle>.hands.npz``."""
    from bikvil_handpose.core import Intrinsics, estimate_demo
    from bikvil_handpose.settings import HandposeSettings
    from bikvil_shared.bundle import open_bundle

    for p in paths:
        out = Path(p + ".hands.npz")
        if out.exists():
            continue
        with open_bundle(p) as b:
            s0, s1 = b.meta.segment
            rgb, depth = [], []
            for _, im, d, _m in b.frames(s0, s1, 1):
                rgb.append(im)
                depth.append(np.nan_to_num(d, nan=0.0).astype(np.float32))
            c, hands = b.camera, b.meta.hands
        cam = Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        res = estimate_demo(rgb, depth, cam, HandposeSettings(), masks=None, hands=hands, where=p)
        np.savez(out, **{f"hands/{k}": v for k, v in res.hands.items()})
    return 0


def run_hands(paths: list[Path]) -> bool:
    if not HANDPOSE_PY.exists():
        print("hands: skipped (no .venv-handpose)")
        return False
    r = subprocess.run([str(HANDPOSE_PY), __file__, "--hands-worker", *map(str, paths)], cwd=ROOT)
    return r.returncode == 0


def hand_found(sd, hands_npz: Path, idx: np.ndarray, truth: dict) -> tuple[int, int]:
    """(frames with a visible hand that was found, frames with a visible hand), over both hands."""
    found = visible = 0
    z = dict(np.load(hands_npz)) if hands_npz.exists() else {}
    hm = truth["hand_mask"][idx]
    for h in sd.hands:
        vis = (hm == HAND_IDS[h]).reshape(len(idx), -1).sum(axis=1) > VISIBLE_PX
        J = z.get(f"hands/{h}")
        det = np.isfinite(J).all(axis=(1, 2)) if J is not None else np.zeros(len(idx), bool)
        found += int((vis & det).sum())
        visible += int(vis.sum())
    return found, visible


def grasp_fractions(demos: list) -> list[str]:
    """Per hand and object, the learner's grasp-step fraction of each demo (paper §IV-B.2, bikvil_learner.grasp:
    contact-and-firm steps among those where the object travels; a grasp needs the median over demos above
    GraspSettings.fraction), as lines ``grasp left_hand->spoon: median 0.80 | 0.86 0.73 ...``."""
    from bikvil_learner import LearnCache, Settings
    from bikvil_learner.grasp import grasp_steps, travel_steps
    from bikvil_learner.learn import _prepare, settings_key     # the learner's own preparation (smoothed)

    st = Settings()
    prep, _ = _prepare(demos, st, LearnCache(persistent=False), settings_key(st))
    out = []
    for h in sorted(prep.hands):
        for o in sorted(prep.points):
            on, mv = grasp_steps(prep.hands[h], prep.points[o], st.grasp), travel_steps(prep.points[o], st.saliency.velocity)
            fr = [float(on[k, mv[k]].mean()) if mv[k].any() else float("nan") for k in range(on.shape[0])]
            out.append(f"grasp {h}->{o}: median {np.nanmedian(fr):.2f} | " + " ".join(f"{x:.2f}" for x in fr))
    return out


def reproduce_from_videos(task: str, seed: int, model, refs: dict, W: int, H: int) -> tuple[bool, dict]:
    """The reproduction from videos: the new scene (synthetic demo NEW_SCENE_INDEX of the seed) rendered from
    ARMAR-6's head camera, perceived with the canonical references the task's first tracked demo fixed (as the
    tracking service's scene queryable does), and Bi-KAC run on the model learned from the tracked demos;
    judged by ground truth as in bench/bench_scene.py (its ``reproduce``)."""
    from bench_scene import reproduce
    from bikvil_cli.newscene import NEW_SCENE_INDEX
    from bikvil_synth.snapshot import render_snapshot
    from bikvil_synth.world import generate_one
    from bikvil_tracking.scene import SceneError, perceive

    sdn = generate_one(task, NEW_SCENE_INDEX, seed)
    snap = render_snapshot(sdn, width=W, height=H)
    try:
        p = perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera,
                     sorted((n, r.category) for n, r in refs.items()), refs)
    except SceneError as e:
        return False, {"scene_refused": str(e)}
    try:
        return reproduce(task, model, p.scene(), sdn)
    except ValueError as e:                  # the controller refuses the model (e.g. no grasp edge)
        return False, {"controller_refused": str(e)}


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--hands-worker":
        return hands_worker(sys.argv[2:])
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", default=TASKS)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--demos", type=int, default=6)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--cache", default="/tmp/bikvil-bench-perception")
    ap.add_argument("--mask-source", default="propagate", choices=["propagate", "cluster", "bundle"])
    ap.add_argument("--no-hands", action="store_true")
    ap.add_argument("--no-graph", action="store_true")
    ap.add_argument("--no-hand-prior", action="store_true", help="track without the detected hands' keypoints")
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.FIELD=VALUE")
    ap.add_argument("--save-demos", type=Path, default=None, metavar="DIR")
    ap.add_argument("--reproduce", action="store_true",
                    help="also reproduce each seed's model from videos in its perceived new scene")
    a = ap.parse_args()
    W, H = (int(x) for x in a.size.lower().split("x"))
    from bikvil_cli.truthcheck import compare, describe, truth_model
    from bikvil_ingest.pipeline import assemble, hand_tracks_from_keypoints
    from bikvil_learner.learn import learn
    from bikvil_shared.trajectory import save
    from bikvil_synth.world import generate_one
    from bikvil_tracking.bundle_input import frames_from_bundle
    from bikvil_tracking.pipeline import track_demo
    from bikvil_tracking.settings import TrackingSettings

    env = {f"BIKVIL_TRACKING_{k.replace('.', '_').upper()}": v for k, v in (x.split("=", 1) for x in a.set)}
    s = TrackingSettings.from_env(env)
    s.masks.mask_source = a.mask_source
    cache = Path(a.cache)
    summary = {}
    for task in a.tasks.split(","):
        for seed in (int(x) for x in a.seeds.split(",")):
            paths = render(task, seed, a.demos, W, H, cache)
            have_hands = not a.no_hands and run_hands(paths)
            all_e, held_e, end_e, found, visible, demos, refs = [], [], [], 0, 0, [], {}
            for i, p in enumerate(paths):
                sd = generate_one(task, i, seed)
                truth = dict(np.load(p.with_name(p.name + ".truth.npz")))
                f = frames_from_bundle(p)
                if a.mask_source != "bundle":
                    f.masks = None                       # what a real recording has
                idx = np.arange(int(truth["segment"][0]), int(truth["segment"][0]) + f.T)
                hp = Path(str(p) + ".hands.npz")
                kp = {}
                if have_hands and hp.exists():
                    kp = {k.split("/", 1)[1]: v for k, v in np.load(hp).items()}
                try:
                    res = track_demo(f, s, refs=refs, hands=None if a.no_hand_prior else kp)
                except ValueError as e:
                    print(f"{task} seed {seed} {p.name}: not tracked: {e}")
                    continue
                for o, r in res.new_refs.items():
                    refs.setdefault(o, r)
                errs = point_errors(res, f, truth, idx)
                for o, e in errs.items():
                    all_e.append(e.ravel())
                    held = held_frames(sd, o)[idx]
                    held_e.append(e[held].ravel())
                    lost = int(np.isnan(e).all(axis=0).sum())
                    end_e.append(float(np.nanmedian(e[-1])))
                    print(f"{task} seed {seed} {p.name} {o}: median {1000 * np.nanmedian(e):.1f} mm"
                          + (f", held {1000 * np.nanmedian(e[held]):.1f} mm" if held.any() else "")
                          + f", end {1000 * end_e[-1]:.1f} mm"
                          + (f" ({lost} of {e.shape[1]} points without a position)" if lost else ""), flush=True)
                hands = None
                if have_hands:
                    fo, vi = hand_found(sd, hp, idx, truth)
                    found, visible = found + fo, visible + vi
                    hands = hand_tracks_from_keypoints(task, f.demo, kp, np.arange(f.T), f.fps) if kp else None
                try:
                    demos.append(assemble(task, f.demo, res.tracks, hands))
                    if a.save_demos is not None:
                        save(demos[-1], a.save_demos / f"{task}_s{seed}" / f"{f.demo}.npz")
                except ValueError as e:
                    print(f"{task} seed {seed} {p.name}: not assembled: {e}")
            row = {"median_mm": 1000 * float(np.nanmedian(np.concatenate(all_e))) if all_e else float("nan"),
                   "held_median_mm": 1000 * float(np.nanmedian(np.concatenate(held_e))) if held_e else float("nan"),
                   "end_median_mm": 1000 * float(np.nanmedian(end_e)) if end_e else float("nan"),
                   "ends_lost": int(sum(x > END_LOST_M for x in end_e)), "ends": len(end_e),
                   "hands_found": found / visible if visible else float("nan")}
            if not a.no_graph and have_hands and demos:
                for line in grasp_fractions(demos):
                    print(f"{task} seed {seed} {line}")
                model = learn(demos)
                cmp = compare(model, truth_model(task, seed, a.demos, keep=[d.demo for d in demos]))
                row["graph_equal"] = bool(cmp["equal"])
                row["demos_learned"] = len(demos)
                print(f"{task} seed {seed} graph: {describe(cmp)}")
                if a.reproduce:
                    row["reproduced"], detail = reproduce_from_videos(task, seed, model, refs, W, H)
                    print(f"{task} seed {seed} reproduction: {json.dumps(detail, default=str)}")
            print(f"{task} seed {seed}: " + json.dumps(row), flush=True)
            summary.setdefault(task, []).append(row)
    print(f"== summary (masks: {a.mask_source}, {W}x{H}, {a.demos} demos per seed)")
    for task, rows in summary.items():
        med = np.nanmedian([r["median_mm"] for r in rows])
        held = np.nanmedian([r["held_median_mm"] for r in rows])
        end = np.nanmedian([r["end_median_mm"] for r in rows])
        line = (f"{task}: point error median {med:.1f} mm, held {held:.1f} mm, end {end:.1f} mm (median over "
                f"{len(rows)} seeds); {sum(r['ends_lost'] for r in rows)} of {sum(r['ends'] for r in rows)} "
                f"object ends more than {100 * END_LOST_M:.0f} cm off")
        hf = [r["hands_found"] for r in rows if np.isfinite(r["hands_found"])]
        if hf:
            line += f"; hands found {100 * np.mean(hf):.1f} %"
        g = [r["graph_equal"] for r in rows if "graph_equal" in r]
        if g:
            line += f"; graph equal {sum(g)} of {len(g)} seeds"
        rep = [r["reproduced"] for r in rows if "reproduced" in r]
        if rep:
            line += f"; reproduced from videos {sum(rep)} of {len(rep)} seeds"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
