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


#: how far round the upright body, towards the person, a side-wrapping hand sits (rad from the pure side):
#: people hold a cup from its back-outer side, so a head camera sees the back of the hand and the knuckles
#: rather than the hand's edge (at 0.33 rad MediaPipe found ~2 % of held cup hands, at 0.9 about half, at
#: 1.25 about 80 %; bench/bench_hands_detect.py). With the thumb kept up the forearm then points inwards.
SIDE_WRAP_BEHIND = 1.25
#: finger closure of a wrap around an upright body (cup, glass, bottle): the fingers curl round it but stay
#: apart, as a relaxed hold does
SIDE_WRAP_CLOSURE = 0.45
#: finger closure of a wrap around a handle bar (kettle): a firm but not fisted hold
HANDLE_CLOSURE = 0.7
#: how far (rad, at most) a handle-holding hand turns about the handle bar so that its palm opens towards the
#: person's eyes (the head camera), with the forearm coming from the person's side as it naturally does,
#: rather than showing the camera only the hand's edge
HANDLE_TURN_TO_VIEW = 0.7
#: where the person's head is, seen from the table (world direction): a handle-holding palm turns towards it
TOWARDS_HEAD = (0.0, -0.75, 0.65)


def side_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, height: float, radius: float,
               closure: float = SIDE_WRAP_CLOSURE, behind: float = SIDE_WRAP_BEHIND) -> Grasp:
    """Wrap the hand around an upright body of ``radius`` at ``height`` from the hand's outer side.

    The palm faces the body from the left (left hand) or right (right hand), ``behind`` rad round towards the
    person; the fingers curl forward around the body and the thumb points up.
    """
    P = s.pose_at(obj, f0)
    u = np.array([-np.cos(behind) if hand == "left_hand" else np.cos(behind), -np.sin(behind), 0.0])
    axis = P[:3, 3] + P[:3, :3] @ np.array([0, 0, height])
    point_w = axis + u * (radius - 0.028)
    fingers = np.cross(u, [0, 0, 1.0]) if hand == "left_hand" else np.cross([0, 0, 1.0], u)
    point = P[:3, :3].T @ (point_w - P[:3, 3])
    return s.grasp(hand, obj, f0, f1, point, _to_obj(P, _unit(fingers)), _to_obj(P, -u), closure)


def _rotate(v: np.ndarray, axis: np.ndarray, a: float) -> np.ndarray:
    """v rotated by angle a about the unit ``axis`` (Rodrigues)."""
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))


def handle_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, point: np.ndarray, body_dir_obj,
                 up_obj=(0, 0, 1.0), closure: float = HANDLE_CLOSURE, turn: float = HANDLE_TURN_TO_VIEW) -> Grasp:
    """Wrap around a handle bar at ``point``; the palm faces ``body_dir_obj`` turned about the bar by up to
    ``turn`` rad towards the head (:data:`TOWARDS_HEAD`); the thumb points up."""
    up = _unit(up_obj)
    n = _unit(body_dir_obj)
    if turn > 0:
        R = s.pose_at(obj, f0)[:3, :3]
        head = R.T @ _unit(TOWARDS_HEAD)
        head = head - up * (head @ up)
        palm = n - up * (n @ up)
        if np.linalg.norm(head) > 1e-6 and np.linalg.norm(palm) > 1e-6:
            head, palm = _unit(head), _unit(palm)
            a = float(np.arctan2(np.cross(palm, head) @ up, palm @ head))   # signed angle palm → head about up
            n = _rotate(n, up, float(np.clip(a, -turn, turn)))
    # hand frame: z = −n; thumb (y for the right hand, −y for the left) = up  ⇒ fingers x = y × z
    thumb = up if hand == "right_hand" else -up
    fingers = np.cross(thumb, -n)
    return s.grasp(hand, obj, f0, f1, point, fingers, n, closure)


#: how far (rad) the fingers of a hand holding a loop handle from above point up out of the horizontal (the
#: hand turns about the handle bar, the forearm drops below it): the forearm then no longer hides the back of the
#: hand from a head camera that looks along it
LOOP_FINGERS_UP = 0.5
#: finger closure of a hold on a loop handle from above: the fingers hook through the loop, loosely curled
LOOP_CLOSURE = 0.5


def loop_top_grasp(s: Script, hand: str, obj: str, f0: int, f1: int, point: np.ndarray, loop_normal_obj,
                   closure: float = LOOP_CLOSURE, fingers_up: float = LOOP_FINGERS_UP) -> Grasp:
    """Hold a loop handle (kettle) at its top from above: the palm faces down onto the object, the fingers go
    through the loop along ±``loop_normal_obj`` (the side pointing away from the person at the grasp), tilted
    up by ``fingers_up`` about the bar, so the head camera sees the back of the hand and the knuckles, not the
    hand's edge as in a side wrap."""
    P = s.pose_at(obj, f0)
    n = _unit(loop_normal_obj)
    f = n if (P[:3, :3] @ n)[1] >= 0 else -n   # world +y: away from the person
    up = _to_obj(P, np.array([0, 0, 1.0]))
    up = _unit(up - f * (up @ f))
    c, si = np.cos(fingers_up), np.sin(fingers_up)
    return s.grasp(hand, obj, f0, f1, point, c * f + si * up, -c * up + si * f, closure)
