"""Place serving tray (paper Table II, Pl_st): both hands lift the tray by its handles and set it down
centred on a static tablemat (tightly-coupled symmetric coordination)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .base import Script, jitter, pose
from .grips import top_grasp

#: the tray lands this close to the tablemat centre (m); it turns by at most YAW_TURN (rad) on the way
CENTRE_SPREAD = 0.002
YAW_TURN = 0.15


def script(s: Script) -> Script:
    # the hands rest further back and higher: the tray starts close to the person
    s.settings = replace(s.settings, rest_left=(-0.24, -0.42, 0.10), rest_right=(0.24, -0.42, 0.10))
    j = jitter(s.rng)
    tray_xy = np.array([s.rng.uniform(-0.1, 0.1), s.rng.uniform(0.04, 0.08)])
    tray_yaw = s.rng.uniform(-0.3, 0.3)
    mat_xy = tray_xy + np.array([s.rng.uniform(-0.12, 0.12), s.rng.uniform(0.36, 0.42)])
    mat_yaw = tray_yaw + 2 * np.pi * s.spread(1)  # the mat lies any way round; the tray keeps facing the person
    mat = s.add("tablemat", "tablemat", pose([*mat_xy, 0.0], mat_yaw))
    tray = s.add("serving_tray", "serving_tray", pose([*tray_xy, 0.0], tray_yaw))
    f_g = s.frame(1.1 * j)
    f0, f1 = f_g + s.frame(0.3 * j), f_g + s.frame(2.4 * j)
    f_rel = f1 + s.frame(0.3 * j)
    P0 = s.start["serving_tray"]
    fwd = P0[:3, :3] @ np.array([1.0, 0, 0])
    top_grasp(s, "left_hand", "serving_tray", f_g + int(s.rng.integers(0, 2)), f_rel, tray.anchors["handle_left"],
              fwd)
    top_grasp(s, "right_hand", "serving_tray", f_g + int(s.rng.integers(0, 2)), f_rel, tray.anchors["handle_right"],
              -fwd)
    centre = mat.anchors["centre"][2]
    end_xy = mat_xy + s.rng.normal(0, CENTRE_SPREAD / 2, 2)
    end_yaw = tray_yaw + s.rng.uniform(-YAW_TURN, YAW_TURN)
    end = pose([*end_xy, centre], end_yaw)
    lift = pose([*(tray_xy + 0.3 * (end_xy - tray_xy)), s.rng.uniform(0.1, 0.16)], 0.5 * (tray_yaw + end_yaw))
    above = end.copy()
    above[2, 3] += 0.06
    s.move("serving_tray", f0, f1, end, via=[lift, above])
    s.truth.update(tray_centre_final=(end[:3, :3] @ tray.anchors["centre"] + end[:3, 3]).tolist(),
                   mat_centre=(s.start["tablemat"][:3, :3] @ mat.anchors["centre"] + np.append(mat_xy, 0.0)).tolist(),
                   both_hold=[int(max(g.f0 for g in s.grasps)), int(f_rel)])
    return s.finish((f_rel + s.frame(1.2)) / s.settings.fps)
