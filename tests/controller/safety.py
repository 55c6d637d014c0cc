"""Randomised safety runs of the controller's run-state machine on the kinematic plant (test and bench).

One run (seed k): a random hand-made task model and scene — sometimes absurd (a target 1 km away, NaN or inf in a
target, a VMP weight, a pose, a grasp point or the points, a scale of 1e6) — then a random sequence of commands
from two operators (alice, bob) interleaved with control cycles, while each operator's heartbeat drops out at
random. Every command that reaches the plant is checked by :class:`WatchedPlant`: finite, and the target
q + dq·dt, the velocity dq and the acceleration (dq − dq_prev)/dt inside the joint limits.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

import handmade as hm
from bikvil_proto import NDArray
from bikvil_proto.controller import Command
from bikvil_controller.plants import KinematicPlant
from bikvil_controller.runner import Runner, RunnerSettings

OPS = ("load", "set_scene", "start", "pause", "resume", "stop", "estop", "reset", "status")
#: how often each op is drawn (estop rarer: it latches, and runs should spend time moving)
OP_WEIGHTS = np.array([1.0, 1.5, 2.0, 1.0, 1.5, 0.7, 0.4, 1.0, 0.5])
OPERATORS = ("alice", "bob")
ABSURD = (1e3, np.nan, np.inf, -np.inf)


class WatchedPlant(KinematicPlant):
    """The kinematic plant counting every command that would break a limit or is not finite."""

    def __init__(self, robot, tol: float = 1e-9):
        super().__init__(robot.lower, robot.upper, robot.home)
        self.robot, self.tol = robot, tol
        self.v_prev = np.zeros_like(self.q)
        self.counts: Counter = Counter()

    def command(self, dq, dt, hands_closed, grasped=None):
        dq = np.asarray(dq, float)
        rb, c, tol = self.robot, self.counts, self.tol
        c["commands"] += 1
        if not (np.isfinite(dq).all() and np.isfinite(dt)):
            c["nonfinite"] += 1
        else:
            target = self.q + dq * dt
            c["position_violations"] += int(np.any(target < rb.lower - tol) or np.any(target > rb.upper + tol))
            c["velocity_violations"] += int(np.any(np.abs(dq) > rb.vmax * (1 + tol)))
            c["acceleration_violations"] += int(np.any(np.abs(dq - self.v_prev) > rb.amax * dt * (1 + tol) + tol))
            c["moving"] += int(np.any(dq != 0))
        self.v_prev = dq
        super().command(dq, dt, hands_closed, grasped)

    def halt(self):
        # a hold: only safe when the arm already stands (the runner brakes first)
        self.counts["halts"] += 1
        self.counts["halt_while_moving"] += int(np.any(self.v_prev != 0))
        self.v_prev = np.zeros_like(self.v_prev)
        super().halt()


def _model_and_world(rng: np.random.Generator):
    kind = rng.choice(["p2p", "p2l", "p2P", "pose", "coordinated"])
    far = rng.random() < 0.15
    if kind == "pose":
        model, world, _ = hm.pose_model()
    elif kind == "coordinated":
        model, world = hm.coordinated()
    else:
        target = rng.uniform(-0.3, 0.3, 3).tolist()
        if far:                                  # a target 1 km away (finite: accepted, limits must hold)
            target = (np.asarray(target) + rng.choice([-1, 1], 3) * 1e3).tolist()
        geom = {"p2p": {"target": target}, "p2l": {"point": target, "direction": rng.normal(size=3).tolist()},
                "p2P": {"point": target, "normal": rng.normal(size=3).tolist()}}[kind]
        model, world = hm.unimanual(kind, geom, side=str(rng.choice(["left", "right"])))
    c = model.edges[-1].constraints[0]
    r = rng.random()
    if r < 0.08:                                 # NaN / inf in the constraint geometry
        g = c.geometry
        name = next(f for f in g.__struct_fields__ if isinstance(getattr(g, f), list))
        v = [list(x) if isinstance(x, list) else x for x in getattr(g, name)]
        if isinstance(v[0], list):
            v[0][0] = float(rng.choice(ABSURD[1:]))
        else:
            v[0] = float(rng.choice(ABSURD[1:]))
        setattr(g, name, v)
    elif r < 0.16 and c.vmp is not None:         # NaN / inf in a VMP weight
        w = c.vmp.weights.to_numpy().copy()
        w[rng.integers(len(w)), rng.integers(w.shape[1])] = rng.choice(ABSURD[1:])
        c.vmp.weights = NDArray.from_numpy(w)
    elif r < 0.20 and c.vmp is not None:         # a VMP goal 1 km away
        c.vmp.goal = (np.asarray(c.vmp.goal) + 1e3).tolist()
    return model, world


def _scene(rng: np.random.Generator, world):
    for o in world.objects.values():             # move the objects a little (new scenes)
        o.pose = o.pose.copy()
        o.pose[:3, 3] += rng.uniform(-0.05, 0.05, 3)
    sc = hm.scene_of(world)
    if rng.random() < 0.25:                      # something absurd in one object
        o = sc.objects[rng.integers(len(sc.objects))]
        what, bad = rng.integers(4), float(rng.choice(ABSURD))
        if what == 0:
            o.pose[int(rng.choice([3, 7, 11]))] = bad
        elif what == 1:
            o.grasp_point = [bad, 0.0, 0.0]
        elif what == 2:
            p = o.points.to_numpy().copy()
            p[rng.integers(len(p)), rng.integers(3)] = bad
            o.points = NDArray.from_numpy(p)
        else:
            o.scale = float(rng.choice([1e6, np.nan, np.inf, -1.0]))
    return sc


def fuzz_run(seed: int, robot, cycles: int = 250) -> Counter:
    """One randomised run; counts of what happened and of every limit violation (all must stay 0)."""
    rng = np.random.default_rng(seed)
    clock = [1000.0]
    plant = WatchedPlant(robot)
    run = Runner("fuzz", robot, plant, RunnerSettings(), clock=lambda: clock[0])
    model, world = _model_and_world(rng)
    counts = Counter(runs=1)
    lost = {op: 0 for op in OPERATORS}           # cycles of heartbeat loss left per operator
    # a sensible opening most of the time, so runs get to move the arms
    script = [("load", "alice"), ("set_scene", "alice"), ("start", "alice")] if rng.random() < 0.8 else []
    for k in range(cycles):
        for op in OPERATORS:
            if lost[op] > 0:
                lost[op] -= 1
            elif rng.random() < 0.01:
                lost[op] = int(rng.integers(5, 40))
                counts["heartbeat_losses"] += 1
            else:
                run.heartbeat(op)
        if script or rng.random() < 0.04:
            op, who = script.pop(0) if script else (str(rng.choice(OPS, p=OP_WEIGHTS / OP_WEIGHTS.sum())),
                                                     str(rng.choice(OPERATORS)))
            kw = {"model": model} if op == "load" else {"scene": _scene(rng, world)} if op == "set_scene" else {}
            r = run.handle(Command(op=op, **kw), who)
            counts[f"cmd_{op}"] += 1
            counts["refused_" + r.code if hasattr(r, "code") else "accepted"] += 1
        clock[0] += run.settings.dt
        run.tick()
        counts[f"cycles_{run.state}"] += 1
    counts["watchdog_halts"] += int("watchdog" in run.message)
    counts.update(plant.counts)
    return counts


VIOLATIONS = ("nonfinite", "position_violations", "velocity_violations", "acceleration_violations",
              "halt_while_moving")


def fuzz(n: int, robot, seed0: int = 0) -> Counter:
    """``n`` seeded runs (seeds seed0 … seed0 + n − 1), counts summed."""
    total = Counter()
    for k in range(n):
        total.update(fuzz_run(seed0 + k, robot))
    for v in VIOLATIONS:
        total.setdefault(v, 0)
    return total
