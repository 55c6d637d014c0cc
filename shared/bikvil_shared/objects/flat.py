"""Flat and elongated objects: serving tray, tablemat, potmat, cutboard, banana, sponge.

Builders take drawn shape parameters ``q`` (metres) and a base colour and return patches and anchors
(object frame, z up, bottom centre at the origin; long axis along x).
"""
from __future__ import annotations

import numpy as np

from .surfaces import Patch, box_patches, revolution, tube

Z = np.array([0.0, 0.0, 1.0])


def serving_tray(q: dict, color) -> tuple[list[Patch], dict]:
    L, W, f, hw, wt = q["length"], q["width"], 0.008, q["wall"], 0.01
    hh = hw + q["handle_rise"]
    ps = box_patches("floor", [-L / 2, -W / 2, 0], [L / 2, W / 2, f], color, res=14)
    for s, nm in ((1, "wall_back"), (-1, "wall_front")):
        lo = [-L / 2 + wt, s * W / 2 - (wt if s > 0 else 0), f]
        hi = [L / 2 - wt, s * W / 2 + (0 if s > 0 else wt), hw]
        ps += box_patches(nm, lo, hi, color, res=10, skip=("-z",))
    for s, nm in ((1, "handle_right"), (-1, "handle_left")):
        lo = [s * L / 2 - (wt if s > 0 else 0), -W / 2, f]
        hi = [s * L / 2 + (0 if s > 0 else wt), W / 2, hh]
        ps += box_patches(nm, lo, hi, tuple(0.8 * np.asarray(color)), res=10, skip=("-z",))
    anchors = {"centre": np.array([0, 0, f]), "handle_right": np.array([L / 2 - wt / 2, 0, hh]),
               "handle_left": np.array([-L / 2 + wt / 2, 0, hh])}
    return ps, anchors


def tablemat(q: dict, color) -> tuple[list[Patch], dict]:
    L, W, t = q["length"], q["width"], 0.003
    ps = box_patches("mat", [-L / 2, -W / 2, 0], [L / 2, W / 2, t], color, res=16, pattern=0.25)
    return ps, {"centre": np.array([0, 0, t])}


def potmat(q: dict, color) -> tuple[list[Patch], dict]:
    R, t = q["radius"], q["thickness"]
    body = Patch("body", revolution([0, R, R, 0], [0, 0, t, t]), (13, 40), color, wrap_v=True, pattern=0.25)
    return [body], {"centre": np.array([0, 0, t]), "rim_radius": np.array([R, 0, 0])}


def cutboard(q: dict, color) -> tuple[list[Patch], dict]:
    L, W, t = q["length"], q["width"], q["thickness"]
    ps = box_patches("board", [-L / 2, -W / 2, 0], [L / 2, W / 2, t], color, res=16, pattern=0.2)
    anchors = {"centre": np.array([0, 0, t]), "grasp": np.array([-L / 2 + 0.015, 0, t]),
               "edge": np.array([L / 2, 0, t / 2])}
    return ps, anchors


def banana(q: dict, color) -> tuple[list[Patch], dict]:
    Rc, Lb, rmax = q["curvature_radius"], q["length"], q["radius"]
    phi = np.linspace(-Lb / (2 * Rc), Lb / (2 * Rc), 7)
    ctrl = np.stack([Rc * np.sin(phi), Rc * (1 - np.cos(phi)), np.full(7, rmax)], axis=1)
    ctrl[:, 1] -= ctrl[:, 1].mean()
    prof = rmax * np.array([0.3, 0.75, 0.97, 1.0, 0.95, 0.7, 0.35])
    body = Patch("body", tube(ctrl, prof, Z, cap=0.04), (40, 16), color, wrap_v=True, pattern=0.15)
    d = ctrl[-1] - ctrl[-2]
    d /= np.linalg.norm(d)
    stem_ctrl = [ctrl[-1] - 0.004 * d, ctrl[-1] + 0.012 * d, ctrl[-1] + 0.022 * d]
    stem = Patch("stem", tube(stem_ctrl, [0.0045, 0.004, 0.0035], Z, cap=0.1), (8, 8), (0.35, 0.25, 0.1),
                 wrap_v=True)
    anchors = {"centre": ctrl[3].copy(), "tip": ctrl[0].copy(), "stem": ctrl[-1] + 0.022 * d}
    return [body, stem], anchors


def sponge(q: dict, color) -> tuple[list[Patch], dict]:
    L, W, H, s = q["length"], q["width"], q["height"], 0.007
    ps = box_patches("scrub", [-L / 2, -W / 2, 0], [L / 2, W / 2, s], (0.1, 0.55, 0.2), res=8, pattern=0.3)
    ps += box_patches("foam", [-L / 2, -W / 2, s], [L / 2, W / 2, H], color, res=8, pattern=0.3, skip=("-z",))
    return ps, {"top_centre": np.array([0, 0, H]), "bottom_centre": np.zeros(3)}
