"""Scene perception figures: keypoint error, objects found, and the reproduction from the perceived scene.

For each task and seed: the new scene (synthetic demo index 1000 of that seed) is rendered from ARMAR-6's
head camera once plainly and once with a hand hovering over each object (``--hand-views``); scene perception
(bikvil_tracking.scene) finds the task's objects from RGB-D alone. References and model: the model is learned
from the ground-truth trajectories of the seed's demos (``--demos``; pour_water from 10, as its p2c needs them),
so its keypoints are the synthetic candidate points, and the reference of each object is those points seen in
frame 0 of the first demo (what the task's first demo fixes). The e2e tier learns from videos instead.

- keypoint error: median over an object's points of ‖perceived − true‖ (base frame), the true points being the
  same candidate points on the new instance; for an object that maps onto itself when turned (a round plate),
  the best over those turns (the turn is not observable);
- found: objects assigned to their true cluster (> 80 % of its pixels the object's) / objects × snapshots;
- reproduction: Bi-KAC (kinematic plant) on the Scene perceived from the plain snapshot, judged by the
  per-task criteria of tests/controller/reproduce.py on the true meshes moved as the perceived objects move.

    .venv/bin/python bench/bench_scene.py --tasks place_spoon_1 --seeds 1          # small first
    .venv/bin/python bench/bench_scene.py                                          # the four tasks × 5 seeds
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "controller"))
sys.path.insert(0, str(ROOT / "tests" / "tracking"))

TASKS = ("place_spoon_1", "pour_water", "place_spoon_banana", "place_serving_tray")
DEMOS_BY_TASK = {"pour_water": 10}


def model_for(task: str, seed: int, n: int):
    from bikvil_learner.learn import learn
    from bikvil_synth.truth import to_demo
    from bikvil_synth.world import generate

    return learn([to_demo(sd) for sd in generate(task, DEMOS_BY_TASK.get(task, n), seed)])


def reproduce(task: str, model, scene, sd) -> tuple[bool, dict]:
    import reproduce as rp
    from bikvil_cli.newscene import world_for_video
    from bikvil_controller.bikac import BiKACSettings
    from bikvil_controller.plants import KinematicPlant
    from bikvil_controller.robot import Robot
    from bikvil_controller.runner import run_offline

    robot = Robot()
    world = world_for_video(scene, sd)
    judge = rp.Judge(task)
    c = run_offline(robot, model, world, KinematicPlant(robot.lower, robot.upper),
                    BiKACSettings(release=task != "pour_water"), on_step=lambda c, r, p: judge.step(c.world),
                    max_time=40.0)
    ok = judge.success(c.world) and not c.failed
    return bool(ok), {**judge.detail, "failed": c.failed}


def run(task: str, seed: int, args) -> dict:
    from bikvil_synth.snapshot import render_snapshot
    from bikvil_synth.world import generate_one
    from bikvil_tracking.scene import SceneError, perceive
    from scene_truth import kp_error, on_true_object, refs_and_points

    sd0, refs, carry = refs_and_points(task, seed)
    sdn = generate_one(task, 1000, seed)
    objs = [(o.name, o.category) for o in sd0.objects]
    views = [None] + ([o.name for o in sdn.objects] if args.hand_views else [])
    out = {"task": task, "seed": seed, "errors_mm": {}, "found": 0, "asked": 0, "seconds": [], "refused": []}
    plain = None
    for hand in views:
        snap = render_snapshot(sdn, hand_over=hand, width=args.width, height=args.height)
        t0 = time.time()
        out["asked"] += len(objs)
        try:
            p = perceive(snap.rgb, snap.depth, snap.K, snap.base_from_camera, objs, refs, carry=carry)
        except SceneError as e:
            out["refused"].append(f"hand over {hand}: {e}")
            continue
        out["seconds"].append(time.time() - t0)
        if hand is None:
            plain = p
        for o in sdn.objects:
            if on_true_object(p, o.name, snap, sdn.objects):
                out["found"] += 1
                e = kp_error(p.found[o.name], snap, o, sdn.poses[o.name][0])
                out["errors_mm"].setdefault(o.name, []).append(round(e * 1000, 1))
    if args.reproduce and plain is not None:
        ok, detail = reproduce(task, model_for(task, seed, args.demos), plain.scene(), sdn)
        out["reproduced"], out["reproduction"] = ok, detail
    elif args.reproduce:
        out["reproduced"] = False
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--demos", type=int, default=6, help="demos the ground-truth model is learned from")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-hand-views", dest="hand_views", action="store_false")
    ap.add_argument("--no-reproduction", dest="reproduce", action="store_false")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    a = ap.parse_args()
    rows = []
    for task in a.tasks:
        for seed in range(a.seeds):
            r = run(task, seed, a)
            rows.append(r)
            print(json.dumps(r), flush=True)
    print("\ntask                 kp error median (mm)  found            reproduced   s/snapshot")
    for task in a.tasks:
        rs = [r for r in rows if r["task"] == task]
        errs = [e for r in rs for v in r["errors_mm"].values() for e in v]
        found, asked = sum(r["found"] for r in rs), sum(r["asked"] for r in rs)
        rep = [r.get("reproduced") for r in rs if "reproduced" in r]
        secs = [s for r in rs for s in r["seconds"]]
        print(f"{task:20s} {statistics.median(errs) if errs else float('nan'):8.1f}"
              f"              {found}/{asked} ({100 * found / max(asked, 1):.1f} %)"
              f"   {sum(map(bool, rep))}/{len(rep)}"
              f"        {statistics.median(secs) if secs else float('nan'):.1f}")
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
