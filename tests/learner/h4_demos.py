"""Small scripted demos for the learner service / CLI / render tests: the right hand carries a spoon from a random
start onto a fixed spot of a static plate; the left hand rests. Metres, z up, T steps (default 30)."""
from __future__ import annotations

import numpy as np

from bikvil_shared.geometry import rotation_about
from bikvil_shared.trajectory import Demo

HAND = np.array([[0, 0, 0]] + [[0.02 * (j // 4 - 2), 0.015 * (j % 4) + 0.02, 0.01] for j in range(20)], float)


def _shapes(rng, n):
    a = rng.uniform(0, 2 * np.pi, n)
    r = 0.12 * np.sqrt(rng.uniform(0, 1, n))
    plate = np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, 0.01, n)], 1)
    spoon = np.stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.01, 0.01, n), rng.uniform(0, 0.006, n)], 1)
    return plate, spoon


def make_demos(n_demos: int, seed: int = 0, task: str = "place_spoon", T: int = 30, n_points: int = 300) -> list[Demo]:
    """``n_demos`` demos of the scripted place task (same point correspondences in all demos)."""
    plate, spoon = _shapes(np.random.default_rng(1234), n_points)
    rng = np.random.default_rng(seed)
    out = []
    s = np.linspace(0, 1, T)
    ease = 3 * s ** 2 - 2 * s ** 3
    for i in range(n_demos):
        plate_pos = np.array([0.5, 0.0, 0.0]) + rng.normal(0, 0.003, 3) * [1, 1, 0]
        start = np.array([0.3, 0.3, 0.0]) + rng.uniform(-0.1, 0.1, 3) * [1, 1, 0]
        goal = plate_pos + np.array([0.02, 0.0, 0.012]) + rng.normal(0, 0.002, 3)
        yaw0, yaw1 = rng.uniform(-1.0, 1.0), 0.3 + rng.normal(0, 0.02)
        pos = start + (goal - start) * ease[:, None]
        pos[:, 2] += 0.15 * np.sin(np.pi * s)          # lift on the way
        yaw = yaw0 + (yaw1 - yaw0) * ease
        R = np.stack([rotation_about(np.array([0, 0, 1.0]), y) for y in yaw])
        sp = np.einsum("tij,pj->tpi", R, spoon) + pos[:, None]
        grip = np.einsum("tij,j->ti", R, np.array([-0.07, 0.0, 0.03])) + pos
        rh = np.einsum("tij,pj->tpi", R, HAND) + grip[:, None]
        lh = np.repeat((HAND + np.array([0.2, -0.4, 0.05]) + rng.normal(0, 0.01, 3))[None], T, axis=0)
        out.append(Demo(task=task, demo=f"demo{i:02d}", time=np.linspace(0, 4.0, T),
                        points={"plate": np.repeat((plate + plate_pos)[None], T, 0).astype(np.float32),
                                "spoon": sp.astype(np.float32)},
                        hands={"right_hand": rh.astype(np.float32), "left_hand": lh.astype(np.float32)},
                        canonical={"plate": plate.astype(np.float32), "spoon": spoon.astype(np.float32)},
                        categories={"plate": "plate", "spoon": "spoon"}))
    return out
