"""Controller figures: Bi-KAC cycle time (two arms, all constraints, QP) and success rate over new scenes.

Run: .venv/bin/python bench/bench_controller.py [--scenes 50] [--tasks place_spoon_5,...] [--solver daqp]
Cycle time: median / p95 of one ``BiKAC.step`` (frames by Kabsch, VMPs, every keypoint task, QP solve) while
both hands transport, per QP solver, on the learned place_spoon_banana (two hands, all its constraints).
Success: each task learned once from 6 synthetic demos (pour_water from 10: its p2c needs ≥ 8), then reproduced on N unseen scenes (other object
instances and poses) in the kinematic plant, judged by tests/controller/reproduce.Judge.
``--video out.mp4`` also renders one MuJoCo reproduction of ``--video-task`` (needs MUJOCO_GL=egl or osmesa).
Prints ``name: value unit`` lines.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "controller"))

import reproduce as rp  # noqa: E402
from bikvil_controller.bikac import BiKAC, BiKACSettings  # noqa: E402
from bikvil_controller.plants import KinematicPlant  # noqa: E402
from bikvil_controller.qp import QPSettings  # noqa: E402
from bikvil_controller.robot import Robot  # noqa: E402


def cycle_times(robot: Robot, solver: str, task: str = "place_spoon_banana") -> list[float]:
    model = rp.learned_model(task)
    scene, insts, _ = rp.new_scene(task, 0)
    world = rp.make_world(scene, insts)
    c = BiKAC(robot, model, world, BiKACSettings(qp=QPSettings(solver=solver)))
    plant = KinematicPlant(robot.lower, robot.upper, robot.home)
    out = []
    while c.t < 40 and not all(p == "done" for p in c.phase.values()):
        q, _ = plant.read()
        transporting = c.transport_t0 is not None and all(c.phase[s] == "transport" for s in ("left", "right"))
        t0 = time.perf_counter()
        res = c.step(q, 0.01)
        dt = time.perf_counter() - t0
        if transporting:
            out.append(dt)
        plant.command(res.dq, 0.01, res.hands_closed)
    n_tasks = sum(len(p.tasks) for p in c.plans.values())
    print(f"cycle_constraints_{solver}: {n_tasks} tasks")
    return out


def video(robot: Robot, task: str, path: str) -> None:
    from bikvil_controller.mujoco_plant import MujocoPlant
    from bikvil_controller.render import RenderUnavailable, VideoRecorder

    plant = MujocoPlant(robot)
    scene, insts, _ = rp.new_scene(task, 0)
    plant.set_world(rp.make_world(scene, insts))
    try:
        rec = VideoRecorder(plant, path)
    except RenderUnavailable as e:
        print(f"video: unavailable ({e})")
        return
    t0 = time.perf_counter()
    ok, d, c = rp.reproduce(task, 0, robot, plant=plant, on_step=lambda c, r, p: rec.capture())
    rec.close()
    print(f"video_frames_{task}: {rec.frames} frames")
    print(f"video_wall_{task}: {time.perf_counter() - t0:.1f} s")
    print(f"video_success_{task}: {int(ok)}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=50, help="new scenes per task")
    ap.add_argument("--tasks", default=",".join(rp.TASKS))
    ap.add_argument("--solvers", default="daqp,proxqp,osqp")
    ap.add_argument("--video", default="", help="render one MuJoCo reproduction to this mp4")
    ap.add_argument("--video-task", default="place_spoon_banana")
    a = ap.parse_args()
    if a.video:
        os.environ.setdefault("MUJOCO_GL", "egl")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    robot = Robot()
    if a.video:
        video(robot, a.video_task, a.video)
    for solver in a.solvers.split(",") if a.solvers else []:
        ts = cycle_times(robot, solver)
        print(f"cycle_median_{solver}: {1e3 * statistics.median(ts):.3f} ms")
        print(f"cycle_p95_{solver}: {1e3 * float(np.percentile(ts, 95)):.3f} ms")
    for task in a.tasks.split(",") if a.scenes > 0 else []:
        t0 = time.perf_counter()
        wins, details = 0, []
        for k in range(a.scenes):
            ok, d, _ = rp.reproduce(task, k, robot)
            wins += ok
            details.append(d)
        print(f"success_{task}: {wins}/{a.scenes} = {100.0 * wins / a.scenes:.0f} %")
        print(f"wall_per_scene_{task}: {(time.perf_counter() - t0) / a.scenes:.2f} s")
        if task == "pour_water":
            over = sum(d.get("spout_over_cup", False) for d in details)
            print(f"spout_over_cup_{task}: {over}/{a.scenes}")
            tilts = [d.get("max_tilt_over_cup_deg", 0.0) for d in details]
            print(f"tilt_over_cup_min_{task}: {min(tilts):.1f} deg")
            print(f"tilt_over_cup_median_{task}: {statistics.median(tilts):.1f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
