"""Pouring (paper Fig. 1): the left hand lifts the cup, the right hand pours into it.

pour_water: cup (left) and kettle (right); the kettle is carried next to the cup and tilted so that its spout
tip travels along a curve into the space above the cup and ends over it. pour_beer: a glass (left) that is
tilted towards the beer bottle (right), whose mouth ends over the tilted rim. Each demo ends while pouring
(the task segment); both hands hold their objects to the last frame.
"""
from __future__ import annotations

import numpy as np

from bikvil_shared.geometry import rotation_about

from dataclasses import replace

from .base import Script, jitter, pose
from .grips import loop_top_grasp, side_grasp

Z = np.array([0.0, 0.0, 1.0])
#: the held cup tilts by up to this angle (rad) in a random direction
CUP_WOBBLE = 0.12
#: the kettle pours from a direction this far (± rad) around the straight line from its start to the cup
APPROACH_SPREAD = 0.6


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _cup_move(s: Script, name: str, height: float, radius: float, j: float, tilt_towards=None,
              tilt: float = 0.0) -> tuple[int, np.ndarray]:
    """Left hand grasps the container and lifts it towards the middle; returns (end frame, end pose)."""
    f_g, f0, f1 = s.frame(1.0 * j), s.frame(1.2 * j), s.frame(2.5 * j)
    side_grasp(s, "left_hand", name, f_g, 10 ** 6, height, radius)
    P0 = s.pose_at(name, f0)
    # where the cup is held for pouring, spread over the demos in all three directions (its end pose is free)
    d = np.array([0.06 + 0.06 * s.spread(1), 0.06 * s.spread(2), 0.05 + 0.07 * s.spread(3)]) + s.rng.normal(0, 0.004, 3)
    # a hand-held cup is never quite upright: a small tilt about a random horizontal axis
    wobble = rotation_about([*s.rng.normal(size=2), 0.0], s.rng.uniform(0.03, CUP_WOBBLE))
    R = wobble @ rotation_about(Z, s.rng.uniform(-0.2, 0.2)) @ P0[:3, :3]
    if tilt_towards is not None:
        e = _unit(np.array([tilt_towards[0], tilt_towards[1], 0.0]))
        R = rotation_about(np.cross(Z, e), tilt) @ R
    end = pose(P0[:3, 3] + d, R=R)
    mid = pose(P0[:3, 3] + 0.5 * d + [0, 0, 0.03], R=R)
    s.move(name, f0, f1, end, via=[mid])
    return f1, end


def _pour_knots(s: Script, container, pourer, C: np.ndarray, tip_obj: np.ndarray, back: np.ndarray,
                rotation, theta_max: float, up_end: float) -> list[np.ndarray]:
    """Poses of the pourer whose tip runs from outside the rim into the space above the container."""
    rim = C[:3, :3] @ container.anchors["rim_centre"] + C[:3, 3]
    r = container.anchors["rim_radius"][0]
    out = []
    for frac, dist, up in ((0.0, r + 0.035, 0.065), (0.35, 0.55 * r, 0.05), (0.7, 0.3 * r, 0.035),
                           (1.0, 0.15 * r, up_end)):
        R = rotation(frac * theta_max)
        tip = rim + back * dist + Z * up
        P = pose(tip - R @ tip_obj, R=R)
        low = (pourer.vertices @ R.T + P[:3, 3])[:, 2].min()
        if low < 0.02:  # a tall pourer held low would reach into the table: hold it higher
            P[2, 3] += 0.02 - low
        out.append(P)
    return out


def _record(s: Script, pourer: str, container: str, tip_anchor: str, theta_max: float, f_pour0: int) -> None:
    s.truth.update(pourer=pourer, container=container, tip_anchor=tip_anchor, tilt_max=float(theta_max),
                   pour_start=int(f_pour0))


def script(s: Script, liquid: str) -> Script:
    if liquid not in ("water", "beer"):
        raise ValueError(f"pour has water or beer, not {liquid!r}")
    # the pour happens 10-30 cm above the table: the head camera looks higher
    s.settings = replace(s.settings, cam_target_lo=(-0.04, 0.02, 0.12), cam_target_hi=(0.04, 0.08, 0.16))
    j = jitter(s.rng)
    cname, pname = ("cup", "kettle") if liquid == "water" else ("glass", "beer_bottle")
    cup = s.add(cname, cname, pose([s.rng.uniform(-0.2, -0.11), s.rng.uniform(0.02, 0.12), 0],
                                   np.pi / 2 + s.rng.uniform(-0.7, 0.7)))
    if liquid == "water":
        pourer = s.add("kettle", "kettle", pose([s.rng.uniform(0.13, 0.2), s.rng.uniform(0.05, 0.14), 0],
                                               np.pi + s.rng.uniform(-0.35, 0.35)))
    else:
        pourer = s.add("beer_bottle", "beer_bottle", pose([s.rng.uniform(0.1, 0.18), s.rng.uniform(0.03, 0.12), 0],
                                                         s.rng.uniform(-np.pi, np.pi)))
    h = cup.params["height"]
    r = cup.params["radius"]
    towards = s.start[pname][:3, 3] - s.start[cname][:3, 3]
    tilt = s.rng.uniform(0.26, 0.5) if liquid == "beer" else 0.0
    f_cup, C = _cup_move(s, cname, 0.45 * h, 0.5 * (r + r * cup.params["taper"]), j,
                         towards if liquid == "beer" else None, tilt)
    f_g, f0 = s.frame(1.3 * j), s.frame(1.5 * j)
    f1, f2 = max(f_cup, s.frame(3.0 * j)), s.frame(4.6 * j)
    if liquid == "water":
        K0 = s.start["kettle"]
        # the loop handle's top, where it leaves the body (see bikvil_shared.objects.kitchen.kettle)
        q = pourer.params
        grip = np.array([-0.75 * q["radius"] - 0.5 * q["handle"], 0.0, 0.97 * q["height"]])
        loop_top_grasp(s, "right_hand", "kettle", f_g, 10 ** 6, grip, [0, 1.0, 0])
        d = rotation_about(Z, s.rng.uniform(-APPROACH_SPREAD, APPROACH_SPREAD)) @ _unit((C[:3, 3] - K0[:3, 3]) * [1, 1, 0])
        psi = np.arctan2(d[1], d[0])
        theta = s.rng.uniform(0.7, 0.95)
        knots = _pour_knots(s, cup, pourer, C, pourer.anchors["spout_tip"], -d,
                            lambda a: rotation_about(Z, psi) @ rotation_about([0, 1, 0], a), theta,
                            s.rng.uniform(0.015, 0.03))
        tip = "spout_tip"
    else:
        B0 = s.start["beer_bottle"]
        side_grasp(s, "right_hand", "beer_bottle", f_g, 10 ** 6, 0.35 * pourer.params["height"],
                   pourer.params["radius"])
        d = _unit((C[:3, 3] - B0[:3, 3]) * [1, 1, 0])
        theta = s.rng.uniform(1.6, 1.95)
        knots = _pour_knots(s, cup, pourer, C, pourer.anchors["mouth"], -d,
                            lambda a: rotation_about(np.cross(Z, d), a) @ B0[:3, :3], theta,
                            s.rng.uniform(0.01, 0.025))
        tip = "mouth"
    lift = s.pose_at(pname, f0).copy()
    lift[:3, 3] = 0.5 * (lift[:3, 3] + knots[0][:3, 3]) + [0, 0, 0.06]
    lift[:3, :3] = knots[0][:3, :3]
    s.move(pname, f0, f1, knots[0], via=[lift])
    s.move(pname, f1, f2, knots[-1], via=knots[1:-1])
    _record(s, pname, cname, tip, theta, f1 + (f2 - f1) // 2)
    s.finish((f2 + s.frame(0.4 * j)) / s.settings.fps)
    for g in s.grasps:
        g.f1 = s.T
    return s
