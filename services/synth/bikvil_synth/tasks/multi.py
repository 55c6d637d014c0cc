"""Two hands, three objects (paper Table II): place cutboard and pan, place spoon and plate, place spoon
and banana. A static object (potmat, tablemat, plate) is the top-level master in each."""
from __future__ import annotations

import numpy as np

from bikvil_shared.geometry import rotation_about

from .base import Script, jitter, pose, yaw_of
from .grips import FLAT_HOLD_CLOSURE, perpendicular_fingers, top_grasp
from .place_spoon import SPOON_PITCH, SPOON_TURN

#: placement precision of a p2p target (m, standard deviation of the landing point)
PLACE_SPREAD = 0.0015
#: how steeply the cutboard is tipped over the pan (rad) and how far it turns in its own plane (± rad, spread)
BOARD_LEAN = 0.4
BOARD_TWIST = 1.4


def _place_on(s: Script, hand: str, name: str, f_g: int, f_end: int, anchor: str, target: np.ndarray,
              yaw: float, grip_point: np.ndarray, fingers_world: np.ndarray, closure: float = FLAT_HOLD_CLOSURE,
              lift: float = 0.1, pitch: float = 0.0) -> None:
    """Grasp ``name`` at f_g, carry it so that its ``anchor`` lands on ``target`` with ``yaw``, release."""
    inst = s.objects[name]
    top_grasp(s, hand, name, f_g, f_end + s.frame(0.25), grip_point, fingers_world, closure)
    R = rotation_about([0, 0, 1], yaw) @ rotation_about([0, 1, 0], pitch)
    end = pose(np.asarray(target, float) - R @ inst.anchors[anchor], R=R)
    P0 = s.pose_at(name, f_g)
    mid = end.copy()
    mid[:3, 3] = 0.5 * (P0[:3, 3] + end[:3, 3]) + [0, 0, lift]
    s.move(name, f_g + s.frame(0.2), f_end, end, via=[mid])


def _centre(s: Script, name: str) -> np.ndarray:
    P = s.start[name]
    return P[:3, :3] @ s.objects[name].anchors["centre"] + P[:3, 3]


def _spoon(s: Script, x, y) -> None:
    sp = s.add("spoon", "spoon", pose([0, 0, 0]))
    yaw = np.pi / 2 + s.rng.uniform(-0.4, 0.4)
    R = rotation_about([0, 0, 1], yaw)
    s.start["spoon"] = pose(np.array([s.rng.uniform(*x), s.rng.uniform(*y), 0]) - R @ sp.anchors["head_centre"],
                            R=R)


def _spoon_to(s: Script, target: np.ndarray, f_g: int, f_end: int, radius: float, rim: float) -> None:
    sp = s.objects["spoon"]
    S0 = s.pose_at("spoon", f_g)
    _place_on(s, "left_hand", "spoon", f_g, f_end, "head_centre", target, yaw_of(S0) + SPOON_TURN * (2 * s.spread(2) - 1),
              sp.anchors["handle"], perpendicular_fingers(S0, [1, 0, 0], "left_hand"), lift=0.1,
              pitch=SPOON_PITCH)
    s.truth["spoon_head_final"] = np.asarray(target).tolist()


def spoon_plate(s: Script) -> Script:
    """Right hand puts the plate centred on the tablemat, the left hand puts the spoon head at its centre."""
    j = jitter(s.rng)
    s.add("tablemat", "tablemat", pose([s.rng.uniform(-0.05, 0.05), s.rng.uniform(0.36, 0.42), 0],
                                      s.rng.uniform(-0.3, 0.3)))
    pl = s.add("plate", "plate", pose([s.rng.uniform(0.12, 0.2), s.rng.uniform(0.04, 0.06), 0],
                                      s.rng.uniform(-np.pi, np.pi)))
    _spoon(s, (-0.3, -0.2), (0.08, 0.12))
    s.start["plate"] = pose(s.start["plate"][:3, 3], yaw_of(s.start["spoon"]) + 2 * np.pi * s.spread(1))
    mat_c = _centre(s, "tablemat")
    to_hand = np.array([0.86, -0.51, 0.0])
    P0 = s.start["plate"]
    rim = P0[:3, :3].T @ to_hand * (pl.params["radius"] - 0.01)
    rim[2] = pl.params["rim"] + 0.002
    f_g, f_p = s.frame(1.0 * j), s.frame(2.8 * j)
    target = mat_c + np.append(s.rng.normal(0, PLACE_SPREAD, 2), 0)
    f_sg, f_se = f_p + s.frame(0.1), f_p + s.frame(1.9 * j)
    _place_on(s, "right_hand", "plate", f_g, f_p, "centre", target + [0, 0, pl.anchors["centre"][2]],
              yaw_of(P0) + s.rng.uniform(-0.5, 0.5), rim, -to_hand, lift=0.05)
    # the plate hand keeps holding until the spoon is down (the two hand groups overlap in time)
    s.grasps[-1].f1 = f_se + s.frame(0.3)
    plate_c = target + [0, 0, pl.anchors["centre"][2]]
    _spoon_to(s, plate_c + np.append(s.rng.normal(0, PLACE_SPREAD, 2), 0), f_sg, f_se, pl.params["radius"],
              pl.params["rim"])
    s.truth.update(plate_centre_final=plate_c.tolist(), mat_centre=mat_c.tolist())
    return s.finish((f_se + s.frame(1.4)) / s.settings.fps)


def spoon_banana(s: Script) -> Script:
    """Uncoordinated: the right hand puts the banana on the tablemat, the left the spoon on the plate."""
    s.add("tablemat", "tablemat", pose([s.rng.uniform(0.22, 0.28), s.rng.uniform(0.32, 0.38), 0],
                                      s.rng.uniform(-0.3, 0.3)))
    pl = s.add("plate", "plate", pose([s.rng.uniform(-0.24, -0.18), s.rng.uniform(0.30, 0.36), 0],
                                      s.rng.uniform(-np.pi, np.pi)))
    ba = s.add("banana", "banana", pose([s.rng.uniform(0.22, 0.3), s.rng.uniform(0.06, 0.1), 0],
                                        s.rng.uniform(-np.pi, np.pi)))
    _spoon(s, (-0.3, -0.22), (0.08, 0.12))
    # spread the static plate's and tablemat's yaws against the placed objects' (their points: any way round)
    s.start["plate"] = pose(s.start["plate"][:3, 3], yaw_of(s.start["spoon"]) + 2 * np.pi * s.spread(1))
    s.start["tablemat"] = pose(s.start["tablemat"][:3, 3], yaw_of(s.start["banana"]) + 2 * np.pi * s.spread(3))
    jl, jr = jitter(s.rng, 0.2), jitter(s.rng, 0.2)
    f_lg, f_le = s.frame(1.0 * jl), s.frame(3.2 * jl)
    f_rg, f_re = s.frame(1.2 * jr), s.frame(3.0 * jr)
    plate_c = _centre(s, "plate")
    _spoon_to(s, plate_c + np.append(s.rng.normal(0, PLACE_SPREAD, 2), 0), f_lg, f_le, pl.params["radius"],
              pl.params["rim"])
    mat_c = _centre(s, "tablemat")
    B0 = s.start["banana"]
    grip = ba.anchors["centre"]
    target = mat_c + np.append(s.rng.normal(0, PLACE_SPREAD, 2), 0) + [0, 0, ba.anchors["centre"][2]]
    _place_on(s, "right_hand", "banana", f_rg, f_re, "centre", target, yaw_of(B0) + s.rng.uniform(-0.6, 0.6), grip,
              perpendicular_fingers(B0, [1, 0, 0], "right_hand"), 0.35, 0.1)
    s.truth.update(plate_centre_final=plate_c.tolist(), mat_centre=mat_c.tolist(),
                   banana_centre_final=target.tolist())
    return s.finish((max(f_le, f_re) + s.frame(1.4)) / s.settings.fps)


def cutboard_pan(s: Script) -> Script:
    """Right hand sets the pan on the potmat (any handle direction), the left tips the cutboard over it."""
    j = jitter(s.rng)
    s.add("potmat", "potmat", pose([s.rng.uniform(-0.05, 0.05), s.rng.uniform(0.38, 0.42), 0],
                                  s.rng.uniform(-np.pi, np.pi)))
    pan = s.add("pan", "pan", pose([s.rng.uniform(0.08, 0.14), s.rng.uniform(0.05, 0.08), 0],
                                   -0.8 + s.rng.uniform(-0.3, 0.3)))
    cb = s.add("cutboard", "cutboard", pose([s.rng.uniform(-0.36, -0.28), s.rng.uniform(0.06, 0.1), 0],
                                            s.rng.uniform(-0.3, 0.3)))
    f_g, f_p = s.frame(1.0 * j), s.frame(2.8 * j)
    pm_c = _centre(s, "potmat")
    P0 = s.start["pan"]
    yaw_end = -1.3 + 1.5 * s.spread(1) + s.rng.uniform(-0.1, 0.1)  # the handle ends anywhere on an arc
    target = pm_c + np.append(s.rng.normal(0, PLACE_SPREAD, 2), 0)
    _place_on(s, "right_hand", "pan", f_g, f_p, "centre", target + [0, 0, pan.anchors["centre"][2]], yaw_end,
              pan.anchors["handle"], perpendicular_fingers(P0, [1, 0, 0], "right_hand"), 0.6, 0.06)
    f_cg, f_ce = f_p - s.frame(0.6 * j), f_p + s.frame(1.6 * j)
    s.grasps[-1].f1 = f_ce + s.frame(0.3)
    # the board's front edge rests on the pan rim opposite the handle, tipped down into the pan
    Pe = pose(target, yaw_end)
    lean = BOARD_LEAN + s.rng.uniform(-0.02, 0.02)
    along = s.rng.uniform(-0.02, 0.02)
    # the board turns in its own (tipped) plane about the edge point, differently in every demo: its far
    # points spread over a plane in the pan's frame (the paper's p2P), the edge stays put (p2p)
    twist = BOARD_TWIST * (2 * s.spread(2) - 1) + s.rng.uniform(-0.05, 0.05)
    yaw_cb = yaw_end
    edge_w = Pe[:3, :3] @ np.array([-0.55 * pan.params["radius"], along, pan.params["height"] + 0.015]) + Pe[:3, 3]
    top_grasp(s, "left_hand", "cutboard", f_cg, 10 ** 6, cb.anchors["grasp"],
              s.start["cutboard"][:3, :3] @ np.array([1.0, 0, 0]))
    Rcb = rotation_about([0, 0, 1], yaw_cb) @ rotation_about([0, 1, 0], lean) @ rotation_about([0, 0, 1], twist)
    end = pose(edge_w - Rcb @ cb.anchors["edge"], R=Rcb)
    C0 = s.pose_at("cutboard", f_cg)
    mid = end.copy()
    mid[:3, 3] = 0.5 * (C0[:3, 3] + end[:3, 3]) + [0, 0, 0.1]
    mid[:3, :3] = rotation_about([0, 0, 1], yaw_cb) @ rotation_about([0, 1, 0], 0.3 * lean)
    s.move("cutboard", f_cg + s.frame(0.2), f_ce, end, via=[mid])
    s.truth.update(pan_centre_final=(target + [0, 0, pan.anchors["centre"][2]]).tolist(),
                   potmat_centre=pm_c.tolist(), cutboard_edge_final=edge_w.tolist())
    s.finish((f_ce + s.frame(0.5)) / s.settings.fps)
    for g in s.grasps:
        g.f1 = min(g.f1, s.T)
    return s


SCRIPTS = {"place_cutboard_pan": cutboard_pan, "place_spoon_plate": spoon_plate,
           "place_spoon_banana": spoon_banana}
