"""Place spoon (paper §VI-A, Table I): the right hand brings the plate, the left hand puts the spoon on it.

Styles:
1. the plate moves next to the spoon (a fixed offset in the spoon's initial frame), then the spoon is lifted
   and its head placed at the plate centre;
2. as 1, but the plate is taken from various positions above the table (held from the first frame);
3. as 1, but the spoon head is placed anywhere on the plate;
4. the plate moves to an arbitrary position on the table, and the spoon head goes to its centre;
5. unimanual: the plate stays, the left hand places the spoon head at its centre.
"""
from __future__ import annotations

import numpy as np

from bikvil_shared.geometry import rotation_about

from .base import Script, jitter, pose, yaw_of
from .grips import perpendicular_fingers, top_grasp

#: the plate centre relative to the spoon head in the spoon's initial frame, styles 1-3 (m)
PLATE_OFFSET_IN_SPOON = np.array([0.0, -0.17, 0.0])
#: the spoon head lands this far from the plate centre at most (styles 1, 2, 4, 5), metres
CENTRE_TOLERANCE = 0.003
#: how far the wrist turns the spoon about its head between pick-up and placement (± rad), spread over the
#: demos, so the handle's points spread over the plate's plane (the paper's p2P constraints of the spoon)
SPOON_TURN = 2 * np.pi / 3
#: the placed spoon's handle rises by this angle (rad), resting towards the rim
SPOON_PITCH = 0.12
#: standard deviation of where the plate lands next to the spoon (m)
PLATE_SPREAD = 0.002


def _spoon_start(s: Script) -> np.ndarray:
    head = np.array([s.rng.uniform(-0.2, -0.1), s.rng.uniform(0.06, 0.14), 0.0])
    yaw = np.pi / 2 + s.rng.uniform(-0.45, 0.45)
    return head, yaw


def _spoon_pose_for_head(spoon, head_world: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """The spoon pose whose head-centre anchor is at ``head_world`` (handle raised by ``pitch``)."""
    R = rotation_about([0, 0, 1], yaw) @ rotation_about([0, 1, 0], pitch)
    return pose(head_world - R @ spoon.anchors["head_centre"], R=R)


def _place_spoon_on(s: Script, spoon, plate_pose: np.ndarray, plate, f_grasp: int, f_end: int,
                    offset: np.ndarray) -> None:
    """Left hand: grasp the spoon at f_grasp, lift it and lay its head at plate centre + ``offset``."""
    S0 = s.pose_at("spoon", f_grasp)
    fingers = perpendicular_fingers(S0, [1, 0, 0], "left_hand")
    top_grasp(s, "left_hand", "spoon", f_grasp, f_end + s.frame(0.25), spoon.anchors["handle"], fingers)
    centre = plate_pose[:3, :3] @ plate.anchors["centre"] + plate_pose[:3, 3]
    target = centre + plate_pose[:3, :3] @ np.asarray(offset, float)
    pitch = SPOON_PITCH
    yaw = yaw_of(S0) + SPOON_TURN * (2 * s.spread(2) - 1) + s.rng.uniform(-0.15, 0.15)
    end = _spoon_pose_for_head(spoon, target, yaw, pitch)
    mid = 0.5 * (S0 + end)
    mid[:3, 3] += [0, 0, s.rng.uniform(0.08, 0.13)]
    mid[:3, :3] = end[:3, :3]
    lift = S0.copy()
    lift[:3, 3] += [0, 0, 0.04]
    f_lift = f_grasp + s.frame(0.2)
    s.move("spoon", f_lift, f_end, end, via=[lift, mid])
    s.truth.update(spoon_head_final=target.tolist(), plate_centre_final=centre.tolist(),
                   plate_floor_radius=float(plate.params["radius"] * plate.params["floor"]))


def _plate_away_from(s: Script, head: np.ndarray, lo, hi, radius: float) -> np.ndarray:
    for _ in range(200):
        c = s.rng.uniform(lo, hi)
        if np.linalg.norm(c[:2] - head[:2]) > radius + 0.1:
            return c
    raise RuntimeError("place_spoon: could not find a free plate position")


def script(s: Script, style: int) -> Script:
    if style not in (1, 2, 3, 4, 5):
        raise ValueError(f"place_spoon has styles 1..5, not {style}")
    j = jitter(s.rng)
    head, yaw = _spoon_start(s)
    spoon = s.add("spoon", "spoon", pose([0, 0, 0]))
    s.start["spoon"] = _spoon_pose_for_head(spoon, head, yaw, 0.0)
    plate = s.add("plate", "plate", pose([0, 0, 0]))
    R = plate.params["radius"]
    S0 = s.start["spoon"]
    fin = S0[:3, :3] @ PLATE_OFFSET_IN_SPOON + head + np.append(s.rng.normal(0, PLATE_SPREAD, 2), 0.0)
    fin[2] = 0.0
    if style == 4:
        fin = _plate_away_from(s, head, [-0.08, 0.0, 0.0], [0.2, 0.3, 0.0], R)
    if style == 5:
        start = _plate_away_from(s, head, [-0.02, 0.06, 0.0], [0.16, 0.24, 0.0], R)
        s.start["plate"] = pose(start, yaw + 2 * np.pi * s.spread(1))
        f_spoon = s.frame(1.2 * j)
        f_end = s.frame(3.4 * j)
        offset = np.append(s.rng.normal(0, CENTRE_TOLERANCE / 3, 2), 0.0)
        _place_spoon_on(s, spoon, s.start["plate"], plate, f_spoon, f_end, offset)
        return s.finish(4.6 * j)
    start = fin + np.array([s.rng.uniform(0.06, 0.22), s.rng.uniform(-0.08, 0.1), 0.0])
    start[1] = max(start[1], 0.06)  # keep clear of the resting hands
    yaw0 = yaw + 2 * np.pi * s.spread(1) + s.rng.uniform(-0.2, 0.2)  # the plate's points: any way round
    if style == 2:
        start[2] = 0.05 + 0.13 * s.spread(3) + s.rng.uniform(0.0, 0.01)  # heights spread over the demos
        tilt = rotation_about([*s.rng.normal(size=2), 0.0], 0.03 + 0.12 * s.spread(4))
        s.start["plate"] = pose(start, R=tilt @ rotation_about([0, 0, 1], yaw0))
    else:
        s.start["plate"] = pose(start, yaw0)
    end = pose(fin, yaw0 + s.rng.uniform(-0.3, 0.3))
    # right hand takes the plate rim on the side facing it (from the first frame in style 2)
    f_g = 0 if style == 2 else s.frame(1.1 * j)
    P0 = s.start["plate"]
    to_hand = np.array([1.0, -0.6, 0.0]) / np.linalg.norm([1.0, -0.6])
    rim = P0[:3, :3].T @ to_hand * (R - 0.01)
    rim[2] = plate.params["rim"] + 0.002
    f_move0, f_move1 = f_g + s.frame(0.3 * j), f_g + s.frame(1.6 * j)
    f_spoon = f_move1 + s.frame(0.2 * j)
    f_end = f_spoon + s.frame(1.8 * j)
    top_grasp(s, "right_hand", "plate", f_g, f_end + s.frame(0.5 * j), rim, -to_hand)
    mid = 0.5 * (P0 + end)
    mid[:3, :3] = end[:3, :3]
    mid[:3, 3] = 0.5 * (P0[:3, 3] + end[:3, 3]) + [0, 0, 0.03]
    s.move("plate", f_move0, f_move1, end, via=[mid])
    if style == 3:
        fr = plate.params["radius"] * plate.params["floor"]
        r, a = 0.75 * fr * np.sqrt(s.rng.uniform(0.1, 1.0)), s.rng.uniform(0, 2 * np.pi)
        offset = np.array([r * np.cos(a), r * np.sin(a), 0.0])
    else:
        offset = np.append(s.rng.normal(0, CENTRE_TOLERANCE / 3, 2), 0.0)
    _place_spoon_on(s, spoon, end, plate, f_spoon, f_end, offset)
    return s.finish((f_end + s.frame(0.5 * j) + s.frame(1.0)) / s.settings.fps)
