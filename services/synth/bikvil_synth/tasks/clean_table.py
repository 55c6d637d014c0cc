"""Clean table (paper §VI task list): the right hand picks up a sponge and wipes the table in overlapping
strokes, the sponge's scrub side flat on the table all along, then puts it down. The table is static scene
(not a tracked object), so the sponge's only possible master is its own initial state."""
from __future__ import annotations

import numpy as np

from bikvil_shared.geometry import rotation_about

from .base import Script, jitter, pose
from .grips import top_grasp

#: wiping strokes per demo (range) and their length (m, range)
STROKES = (3, 5)
STROKE_LENGTH = (0.10, 0.18)


def script(s: Script) -> Script:
    j = jitter(s.rng)
    yaw0 = s.rng.uniform(-0.5, 0.5)
    sp = s.add("sponge", "sponge", pose([s.rng.uniform(0.12, 0.22), s.rng.uniform(0.04, 0.08), 0], yaw0))
    f_g = s.frame(1.0 * j)
    n = int(s.rng.integers(STROKES[0], STROKES[1] + 1))
    stroke_f = s.frame(0.55 * j)
    centre = np.array([s.rng.uniform(-0.08, 0.08), s.rng.uniform(0.08, 0.16), 0.0])
    L = s.rng.uniform(*STROKE_LENGTH)
    heading = s.rng.uniform(-0.4, 0.4)
    d = rotation_about([0, 0, 1], heading) @ np.array([1.0, 0, 0])
    side = rotation_about([0, 0, 1], heading) @ np.array([0, 1.0, 0])
    f = f_g + s.frame(0.2)
    start = s.pose_at("sponge", f)
    f_first = f + s.frame(1.0 * j)
    first = pose(centre - 0.5 * L * d, yaw0 + heading)
    mid = first.copy()
    mid[:3, 3] = 0.5 * (start[:3, 3] + first[:3, 3]) + [0, 0, 0.05]
    s.move("sponge", f, f_first, first, via=[mid])
    f = f_first
    for k in range(n):
        sign = 1 if k % 2 == 0 else -1
        p = centre + sign * 0.5 * L * d + side * 0.035 * (k + 1)
        yaw = yaw0 + heading + s.rng.uniform(-0.15, 0.15)
        s.move("sponge", f, f + stroke_f, pose(p, yaw))
        f += stroke_f
    top_grasp(s, "right_hand", "sponge", f_g, f + s.frame(0.25), sp.anchors["top_centre"],
              np.array([-1.0, 0.3, 0.0]))  # fingers across the view: a hand seen side-on is found
    s.truth.update(strokes=n, wipe_centre=centre.tolist(), on_table=True)
    return s.finish((f + s.frame(1.3)) / s.settings.fps)
