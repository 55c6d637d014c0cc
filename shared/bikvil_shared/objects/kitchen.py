"""Round kitchen objects: cup, glass, kettle, beer bottle, plate, pan, spoon.

Each builder takes drawn shape parameters ``q`` (metres) and a base colour, and returns the patches and the
named anchors (object frame, z up, bottom at z = 0, the axis of revolution on the z axis).
"""
from __future__ import annotations

import numpy as np

from .surfaces import Patch, ellipsoid, revolution, tube

Y = np.array([0.0, 1.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])


def _wall_r(rb: float, rt: float, h: float, z: float) -> float:
    return rb + (rt - rb) * z / h


def cup(q: dict, color) -> tuple[list[Patch], dict]:
    h, rt, rb, t, f, hs = q["height"], q["radius"], q["radius"] * q["taper"], 0.004, 0.008, q["handle"]
    rm = 0.5 * (rb + rt) + q["bulge"]
    body = Patch("body", revolution([0, rb, rm, rt, rt - t, rm - t, rb - t, 0],
                                    [0, 0, h / 2, h, h, h / 2, f, f]), (36, 40), color, wrap_v=True)
    z1, z2 = 0.78 * h, 0.3 * h
    r1, r2 = _wall_r(rb, rt, h, z1), _wall_r(rb, rt, h, z2)
    ctrl = [[r1 - 0.003, 0, z1], [r1 + 0.7 * hs, 0, z1 + 0.004], [max(r1, r2) + hs, 0, 0.5 * (z1 + z2)],
            [r2 + 0.7 * hs, 0, z2 - 0.004], [r2 - 0.003, 0, z2]]
    handle = Patch("handle", tube(ctrl, [0.005] * 5, Y, cap=0.0), (20, 10), color, wrap_v=True)
    anchors = {"rim_centre": np.array([0, 0, h]), "centre": np.array([0, 0, f]),
               "handle": np.array(ctrl[2], float), "rim_radius": np.array([rt, 0, 0]),
               "body_side": np.array([rm, 0, h / 2])}
    return [body, handle], anchors


def glass(q: dict, color) -> tuple[list[Patch], dict]:
    h, rt, rb, t, f = q["height"], q["radius"], q["radius"] * q["taper"], 0.003, 0.012
    rm = 0.5 * (rb + rt)
    body = Patch("body", revolution([0, rb, rm, rt, rt - t, rm - t, rb - t, 0],
                                    [0, 0, h / 2, h, h, h / 2, f, f]), (36, 40), color, wrap_v=True)
    anchors = {"rim_centre": np.array([0, 0, h]), "centre": np.array([0, 0, f]),
               "rim_radius": np.array([rt, 0, 0]), "body_side": np.array([rm, 0, h / 2])}
    return [body], anchors


def beer_bottle(q: dict, color) -> tuple[list[Patch], dict]:
    H, R, rn = q["height"], q["radius"], q["neck"]
    r = [0, R, R, 0.8 * R, rn, rn, 1.2 * rn, 0.85 * rn, 0]
    z = [0, 0, 0.58 * H, 0.7 * H, 0.8 * H, 0.95 * H, 0.97 * H, H, H]
    body = Patch("body", revolution(r, z), (41, 36), color, wrap_v=True)
    label = Patch("label", revolution([R + 0.0008, R + 0.0008], [0.2 * H, 0.45 * H]), (6, 36),
                  (0.9, 0.85, 0.6), wrap_v=True, pattern=0.3)
    anchors = {"mouth": np.array([0, 0, H]), "body_side": np.array([R, 0, 0.35 * H]),
               "rim_radius": np.array([rn, 0, 0])}
    return [body, label], anchors


def kettle(q: dict, color) -> tuple[list[Patch], dict]:
    h, R, sl, hs = q["height"], q["radius"], q["spout"], q["handle"]
    r = [0, 0.85 * R, R, 0.97 * R, 0.72 * R, 0.55 * R, 0.14 * R, 0.12 * R, 0]
    z = [0, 0, 0.3 * h, 0.6 * h, 0.9 * h, h, h, h + 0.02, h + 0.025]
    body = Patch("body", revolution(r, z), (41, 40), color, wrap_v=True)
    a = np.deg2rad(q["spout_angle"])
    base = np.array([0.8 * R, 0, 0.3 * h])
    root = np.array([0.99 * R, 0, 0.36 * h])
    tip = root + sl * np.array([np.cos(a), 0, np.sin(a)])
    mid = 0.5 * (root + tip) + np.array([0.01, 0, -0.01])
    spout = Patch("spout", tube([base, root, mid, tip], [0.02, 0.016, 0.011, 0.008], Y, cap=0.0),
                  (24, 14), color, wrap_v=True)
    top, bot = np.array([-0.62 * R, 0, 0.93 * h]), np.array([-0.97 * R, 0, 0.33 * h])
    ctrl = [top, [-0.75 * R - 0.5 * hs, 0, 0.97 * h], [-R - hs, 0, 0.72 * h], [-R - 0.8 * hs, 0, 0.45 * h], bot]
    handle = Patch("handle", tube(ctrl, [0.009] * 5, Y, cap=0.0), (24, 12), (0.12, 0.12, 0.12), wrap_v=True)
    anchors = {"spout_tip": tip, "handle": np.array(ctrl[2], float), "lid_top": np.array([0, 0, h + 0.025]),
               "spout_dir": np.array([np.cos(a), 0, np.sin(a)])}
    return [body, spout, handle], anchors


def plate(q: dict, color) -> tuple[list[Patch], dict]:
    R, fr, h, t = q["radius"], q["radius"] * q["floor"], q["rim"], 0.004
    body = Patch("body", revolution([0, fr, R, R - 0.002, fr - 0.003, 0], [0, 0, h, h + t, t, t]),
                 (26, 48), color, wrap_v=True)
    anchors = {"centre": np.array([0, 0, t]), "rim_right": np.array([R, 0, h + t]),
               "floor_radius": np.array([fr, 0, 0])}
    return [body], anchors


def pan(q: dict, color) -> tuple[list[Patch], dict]:
    R, h, t, L = q["radius"], q["height"], 0.005, q["handle"]
    body = Patch("body", revolution([0, 0.9 * R, R, R, R - t, 0.9 * R - t, 0], [0, 0, 0.3 * h, h, h, t, t]),
                 (31, 48), color, wrap_v=True)
    ctrl = [[0.97 * R, 0, 0.75 * h], [R + 0.04, 0, 0.85 * h], [R + 0.5 * L, 0, h + 0.01], [R + L, 0, h + 0.025]]
    handle = Patch("handle", tube(ctrl, np.array([[0.008, 0.012]] * 4), Y, cap=0.08), (24, 12),
                   (0.08, 0.06, 0.05), wrap_v=True)
    anchors = {"centre": np.array([0, 0, t]), "handle": np.array([R + 0.65 * L, 0, h + 0.015]),
               "rim_radius": np.array([R, 0, h])}
    return [body, handle], anchors


def spoon(q: dict, color) -> tuple[list[Patch], dict]:
    L, a, b, c, rise = q["length"], q["head_length"], q["head_width"], 0.006, q["rise"]
    xh = L / 2 - a
    head = Patch("head", ellipsoid([xh, 0, c], [a, b, c]), (16, 28), color, wrap_v=True, pattern=0.05)
    xs = np.linspace(xh - a + 0.006, -L / 2, 5)
    zs = c + rise * np.linspace(0, 1, 5) ** 1.5
    w = q["handle_width"]
    rad = np.stack([np.linspace(0.6 * w, w, 5), np.full(5, 0.0022)], axis=1)
    handle = Patch("handle", tube(np.stack([xs, np.zeros(5), zs], axis=1), rad, Z, cap=0.05),
                   (30, 10), color, wrap_v=True, pattern=0.05)
    anchors = {"head_centre": np.array([xh, 0, 0.0]), "head_top": np.array([xh, 0, 2 * c]),
               "handle": np.array([xs[3], 0, zs[3]])}
    return [head, handle], anchors
