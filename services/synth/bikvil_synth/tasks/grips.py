"""How a hand takes hold of an object: grasp point and hand directions in the object frame.

Three kinds: a top grasp (palm down, e.g. spoon handle, plate rim, tray handle), a side wrap around an
upright body (cup, glass, bottle) and a handle wrap (kettle). Directions are chosen in the world at the
frame of the grasp and expressed in the object frame, so the hand then moves rigidly with the object.
"""
from __future__ import annotations

import numpy as np

from .base import Grasp, Script


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _to_obj(P: np.ndarray, d_world: np.ndarray) -> np.ndarray:
    return P[:3, :3].T @ d_world


#: finger closure of a hold from above on a flat or thin object (0 open, 1 fist): kept low, so that the
#: fingers stay visible and a hand detector (MediaPipe) still finds the hand — 0.25 found about 80 % of held
#: hands in place-spoon renders, 0.6 under 40 %
FLAT_HOLD_CLOSURE = 0.25


def top_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, point: np.ndarray,
              fingers_world: np.ndarray, closure: float = FLAT_HOLD_CLOSURE) -> Grasp:
    """Palm down over ``point`` (object frame), fingers along ``fingers_world`` (horizontal part used)."""
    P = s.pose_at(obj, f0)
    d = np.asarray(fingers_world, float).copy()
    d[2] = 0.0
    d = _unit(d) + np.array([0, 0, -0.25])  # fingers slope down a little towards the object
    return s.grasp(hand, obj, f0, f1, point, _to_obj(P, _unit(d)), _to_obj(P, np.array([0, 0, -1.0])), closure)


#: the way a hand's fingers naturally point when it reaches forward: inwards and away from the person
NATURAL_FINGERS = {"left_hand": (0.6, 0.8, 0.0), "right_hand": (-0.6, 0.8, 0.0)}


def perpendicular_fingers(P: np.ndarray, axis_obj: np.ndarray, hand: str) -> np.ndarray:
    """A horizontal world direction across an object axis, the one closest to the hand's natural direction."""
    prefer_world = NATURAL_FINGERS[hand]
    a = P[:3, :3] @ np.asarray(axis_obj, float)
    d = np.cross([0, 0, 1.0], a)
    d[2] = 0
    d = _unit(d)
    return d if d @ np.asarray(prefer_world, float) >= 0 else -d


def side_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, height: float, radius: float,
               closure: float = 0.55) -> Grasp:
    """Wrap the hand around an upright body of ``radius`` at ``height`` from the hand's outer side.

    The palm faces the body from the left (left hand) or right (right hand), slightly from the person's
    side; the fingers point forward around the body and the thumb up.
    """
    P = s.pose_at(obj, f0)
    u = _unit(np.array([-1.0 if hand == "left_hand" else 1.0, -0.35, 0.0]))
    axis = P[:3, 3] + P[:3, :3] @ np.array([0, 0, height])
    point_w = axis + u * (radius - 0.028)
    fingers = np.cross(u, [0, 0, 1.0]) if hand == "left_hand" else np.cross([0, 0, 1.0], u)
    point = P[:3, :3].T @ (point_w - P[:3, 3])
    return s.grasp(hand, obj, f0, f1, point, _to_obj(P, _unit(fingers)), _to_obj(P, -u), closure)


def handle_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, point: np.ndarray, body_dir_obj,
                 up_obj=(0, 0, 1.0), closure: float = 0.9) -> Grasp:
    """Wrap around a handle bar at ``point``; the palm faces ``body_dir_obj``, the thumb points up."""
    n = _unit(body_dir_obj)
    up = _unit(up_obj)
    # hand frame: z = −n; thumb (y for the right hand, −y for the left) = up  ⇒ fingers x = y × z
    thumb = up if hand == "right_hand" else -up
    fingers = np.cross(thumb, -n)
    return s.grasp(hand, obj, f0, f1, point, fingers, n, closure)
