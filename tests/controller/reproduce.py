"""Reproduction of learned synthetic tasks: learn from synthetic demos, build a new scene with other object
instances, run Bi-KAC, and judge the result by a per-task success criterion (tests and bench)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.controller import Scene, SceneObject
from bikvil_controller.scene import build_world

#: the four reproduction tasks (synthetic task style names)
TASKS = ("place_spoon_5", "pour_water", "place_serving_tray", "place_spoon_banana")
#: demos to learn from, and their seed; new scenes come from demo indices ≥ SCENE_OFFSET
N_DEMOS, SEED, SCENE_OFFSET = 6, 0, 1000
#: tasks learned from more demos: pouring needs the p2c on the kettle (≥ min_demos_p2c = 8 demos) that tilts it
N_DEMOS_BY_TASK = {"pour_water": 10}
#: the kettle counts as pouring when tilted more than this with its spout over the cup, degrees
POUR_TILT_DEG = 30.0


@lru_cache(maxsize=None)
def learned_model(task: str):
    from bikvil_learner.learn import learn
    from bikvil_synth.truth import to_demo
    from bikvil_synth.world import generate

    return learn([to_demo(sd) for sd in generate(task, N_DEMOS_BY_TASK.get(task, N_DEMOS), SEED)])


def new_scene(task: str, k: int):
    """Scene k of ``task``: the initial state of an unseen synthetic demo (new instances and poses)."""
    from bikvil_synth.world import generate_one

    sd = generate_one(task, SCENE_OFFSET + k, SEED)
    t0 = 0
    objs = [SceneObject(name=o.name, category=o.category, pose=sd.poses[o.name][t0].ravel().tolist(),
                        points=NDArray.from_numpy(o.points.astype(np.float64)))
            for o in sd.objects]
    scene = Scene(objects=objs)
    insts = {o.name: o for o in sd.objects}
    return scene, insts, sd


def make_world(scene, insts):
    world = build_world(scene)
    for name, o in world.objects.items():
        o.anchors = dict(insts[name].anchors)
        o.mesh_vertices = insts[name].vertices
    return world


def anchor(world, name: str, a: str) -> np.ndarray:
    o = world.objects[name]
    return o.pose[:3, :3] @ o.anchors[a] + o.pose[:3, 3]


def tilt_deg(world, name: str) -> float:
    return float(np.degrees(np.arccos(np.clip(world.objects[name].pose[2, 2], -1, 1))))


class Judge:
    """Per-task success criterion, fed every control cycle."""

    def __init__(self, task: str):
        self.task = task
        self.poured = False
        self.detail: dict = {}

    def step(self, world) -> None:
        if self.task == "pour_water":
            tip, rim = anchor(world, "kettle", "spout_tip"), anchor(world, "cup", "rim_centre")
            r = float(np.linalg.norm(world.objects["cup"].anchors["rim_radius"]))
            over = np.linalg.norm((tip - rim)[:2]) < r and tip[2] > rim[2]
            tilt = tilt_deg(world, "kettle")
            self.spout_over_cup = getattr(self, "spout_over_cup", False) or bool(over)
            self.max_tilt_over_cup = max(getattr(self, "max_tilt_over_cup", 0.0), tilt if over else 0.0)
            if over and tilt > POUR_TILT_DEG:
                self.poured = True

    def success(self, world) -> bool:
        t = self.task
        d = self.detail
        if t.startswith("place_spoon"):
            d["spoon_head_to_plate_centre"] = float(np.linalg.norm(
                (anchor(world, "spoon", "head_centre") - anchor(world, "plate", "centre"))[:2]))
            ok = d["spoon_head_to_plate_centre"] < 0.02
            if t == "place_spoon_banana":
                d["banana_to_mat_centre"] = float(np.linalg.norm(
                    (anchor(world, "banana", "centre") - anchor(world, "tablemat", "centre"))[:2]))
                ok = ok and d["banana_to_mat_centre"] < 0.05
            return bool(ok)
        if t == "pour_water":
            d.update(poured=self.poured, spout_over_cup=getattr(self, "spout_over_cup", False),
                     max_tilt_over_cup_deg=round(getattr(self, "max_tilt_over_cup", 0.0), 1))
            return self.poured
        if t == "place_serving_tray":
            d["tray_to_mat_centre"] = float(np.linalg.norm(
                (anchor(world, "serving_tray", "centre") - anchor(world, "tablemat", "centre"))[:2]))
            d["tray_tilt_deg"] = tilt_deg(world, "serving_tray")
            return d["tray_to_mat_centre"] < 0.03 and d["tray_tilt_deg"] < 10
        raise ValueError(task)


def reproduce(task: str, k: int, robot, plant=None, settings=None, on_step=None):
    """Run scene k of ``task``; returns (success, detail, controller). ``on_step(c, res, plant)`` each cycle."""
    extra = on_step
    from bikvil_controller.bikac import BiKACSettings
    from bikvil_controller.plants import KinematicPlant
    from bikvil_controller.runner import run_offline

    model = learned_model(task)
    scene, insts, _ = new_scene(task, k)
    world = make_world(scene, insts)
    plant = plant or KinematicPlant(robot.lower, robot.upper)
    judge = Judge(task)
    st = settings or BiKACSettings()   # pour_water holds the kettle: BiKACSettings.hold_tasks
    limits = {"ok": True}
    tol = 1e-9 if plant.name == "kinematic" else 5e-3  # physics: position actuators settle ~1 mm past a limit

    def on_step(c, res, p):
        judge.step(c.world)
        q, _ = p.read()
        limits["ok"] &= robot.within_limits(q, tol)
        if extra is not None:
            extra(c, res, p)

    c = run_offline(robot, model, world, plant, st, on_step=on_step, max_time=40.0)
    ok = judge.success(c.world) and not c.failed and limits["ok"]
    judge.detail.update(failed=c.failed, limits_ok=limits["ok"], phases=dict(c.phase), t=round(c.t, 2))
    return ok, judge.detail, c
