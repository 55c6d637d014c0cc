"""A small scripted world for the learner's tests (independent of bikvil_synth): rigid point clouds moved by
scripted poses, hands rigidly attached to what they hold. World z up, metres, table at z = 0.

``make(style, n, seed)`` returns a list of :class:`bikvil_shared.trajectory.Demo`. Styles:
- ``place_spoon``: the right hand slides the plate to the spoon; the left hand lifts the spoon, turns it
  and lays its head on the plate centre (paper Pl¹_sp);
- ``place_spoon_above``: as ``place_spoon`` but the plate starts held above the table at various heights (Pl²_sp);
- ``tray``: both hands carry a tray from various places onto the centre of a static tablemat (Pl_st);
- ``pour``: the right hand brings the cup, the left hand brings the kettle and tilts its spout over the cup;
- ``unimanual``: the left hand places the spoon on a static plate (Pl⁵_sp);
- ``two_tasks``: left hand puts the spoon on a static plate, right hand the banana on a static tablemat
  lying on boxes of various heights.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from bikvil_shared.geometry import rotation_about
from bikvil_shared.trajectory import Demo, validate

RAW_STEPS = 50
DURATION = 5.0


def _disc(rng, n, r, h=0.015):
    a = rng.uniform(0, 2 * np.pi, n)
    rr = r * np.sqrt(rng.uniform(0, 1, n))
    rim = np.arange(n) % 3 == 0
    rr[rim] = r
    return np.stack([rr * np.cos(a), rr * np.sin(a), np.where(rim, h, 0.0)], axis=1)


def _box(rng, n, sx, sy, sz):
    return rng.uniform(-0.5, 0.5, (n, 3)) * np.array([sx, sy, sz]) + np.array([0, 0, sz / 2])


def _spoon(rng, n):
    k = n * 2 // 3
    handle = np.stack([rng.uniform(-0.10, 0.04, k), rng.uniform(-0.006, 0.006, k), rng.uniform(0, 0.006, k)], 1)
    a = rng.uniform(0, 2 * np.pi, n - k)
    rr = np.sqrt(rng.uniform(0, 1, n - k))
    head = np.stack([0.065 + 0.025 * rr * np.cos(a), 0.018 * rr * np.sin(a), 0.004 * rr], 1)
    return np.concatenate([handle, head])


def _cylinder(rng, n, r, h):
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(0, h, n)], 1)


def _kettle(rng, n):
    body = _cylinder(rng, n - 40, 0.07, 0.16)
    spout = np.stack([np.linspace(0.07, 0.15, 40), np.zeros(40), np.linspace(0.08, 0.15, 40)], 1)
    return np.concatenate([body, spout])


SHAPES = {"plate": lambda r: _disc(r, 300, 0.12), "spoon": lambda r: _spoon(r, 300),
          "tray": lambda r: _box(r, 300, 0.4, 0.3, 0.02),
          "tablemat": lambda r: _box(r, 200, 0.45, 0.35, 0.004), "cup": lambda r: _cylinder(r, 300, 0.04, 0.1),
          "kettle": lambda r: _kettle(r, 300), "banana": lambda r: _box(r, 200, 0.18, 0.04, 0.035)}

#: hand joints (21, 3) in the hand frame: wrist at 0, five fingers of four joints along +x; joint 9 at x = 0.065
HAND = np.array([[0.0, 0.0, 0.0]] + [[0.04 + 0.025 * k, (f - 2) * 0.02, 0.0] for f in range(5) for k in range(1, 5)])


def _pose(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _yaw(a):
    return rotation_about([0, 0, 1], a)


def _path(T0, T1, t0, t1, lift=0.0, n=RAW_STEPS):
    """Poses (n, 4, 4): still at T0 until phase t0, smooth blend to T1 by t1 (optional lift), then still."""
    s = np.clip((np.linspace(0, 1, n) - t0) / (t1 - t0), 0, 1)
    s = 3 * s ** 2 - 2 * s ** 3
    R0, R1 = T0[:3, :3], T1[:3, :3]
    rv = Rotation.from_matrix(R0.T @ R1).as_rotvec()
    out = np.zeros((n, 4, 4))
    for i, si in enumerate(s):
        R = R0 @ Rotation.from_rotvec(rv * si).as_matrix()
        p = T0[:3, 3] * (1 - si) + T1[:3, 3] * si + np.array([0, 0, lift * np.sin(np.pi * si)])
        out[i] = _pose(R, p)
    return out


def _apply(poses, pts):
    return np.einsum("tij,pj->tpi", poses[:, :3, :3], pts) + poses[:, None, :3, 3]


def _hand_on(poses, grip):
    """Hand joints over time held rigidly at object-frame point ``grip`` (palm down, 3 cm above)."""
    off = _pose(np.eye(3), np.asarray(grip) + np.array([-0.065, 0, 0.03]))
    return _apply(np.einsum("tij,jk->tik", poses, off), HAND)


def _demo(task, i, shapes, poses, hands, rng, noise):
    """A demo seen by its own camera (random pose per demo) with Gaussian point noise ``noise`` (m)."""
    cam = _pose(rotation_about([1, 0, 0], rng.uniform(-0.3, 0.3)) @ _yaw(rng.uniform(-0.5, 0.5)),
                rng.uniform(-0.2, 0.2, 3) + np.array([0, 0, 0.8]))

    def seen(x):
        return (x @ cam[:3, :3].T + cam[:3, 3] + rng.normal(0, noise, x.shape)).astype(np.float32)

    return validate(Demo(task=task, demo=f"d{i:02d}", time=np.linspace(0, DURATION, RAW_STEPS),
                         points={o: seen(_apply(poses[o], shapes[o])) for o in poses},
                         hands={h: seen(v) for h, v in hands.items()},
                         canonical={o: shapes[o].astype(np.float32) for o in poses},
                         categories={o: o for o in poses}))


def make(style: str, n: int = 6, seed: int = 0, noise: float = 0.005) -> list[Demo]:
    rng = np.random.default_rng(seed)
    shapes = {k: f(np.random.default_rng(7)) for k, f in SHAPES.items()}
    demos = []
    for i in range(n):
        u = rng.uniform
        if style in ("place_spoon", "place_spoon_above"):
            sp0 = _pose(_yaw(u(0, 2 * np.pi)), [u(0.1, 0.3), u(-0.1, 0.1), 0.0])
            head = sp0[:3, :3] @ np.array([0.065, 0, 0]) + sp0[:3, 3]
            z0 = u(0.05, 0.25) if style == "place_spoon_above" else 0.0
            pl_yaw = u(0, 2 * np.pi)
            pl0 = _pose(_yaw(pl_yaw), [u(-0.35, -0.15), u(-0.15, 0.15), z0])
            pl1 = _pose(_yaw(pl_yaw), [head[0], head[1], 0.0])
            sp_yaw = u(0, 2 * np.pi)
            R1 = _yaw(sp_yaw)
            sp1 = _pose(R1, np.array([head[0], head[1], 0.016]) - R1 @ np.array([0.065, 0, 0]))
            plate, spoon = _path(pl0, pl1, 0.0, 0.5), _path(sp0, sp1, 0.45, 1.0, lift=0.08)
            demos.append(_demo("place_spoon", i, shapes, {"plate": plate, "spoon": spoon},
                               {"right_hand": _hand_on(plate, [0.12, 0, 0]),
                                "left_hand": _hand_on(spoon, [-0.07, 0, 0])}, rng, noise))
        elif style == "tray":
            tm = _pose(_yaw(u(-0.5, 0.5)), [u(-0.2, 0.2), u(-0.2, 0.2), 0.0])
            tr0 = _pose(_yaw(u(-1, 1)), [u(-0.5, 0.5), u(0.4, 0.7), u(0.0, 0.3)])
            tr1 = tm @ _pose(np.eye(3), [0, 0, 0.004])
            tray = _path(tr0, tr1, 0.0, 0.9, lift=0.1)
            demos.append(_demo("tray", i, shapes, {"tray": tray, "tablemat": _path(tm, tm, 0, 1)},
                               {"left_hand": _hand_on(tray, [0, 0.15, 0.02]),
                                "right_hand": _hand_on(tray, [0, -0.15, 0.02])}, rng, noise))
        elif style == "pour":
            cup0 = _pose(np.eye(3), [u(-0.4, -0.2), u(-0.2, 0.2), 0.0])
            cup1 = _pose(np.eye(3), [u(-0.1, 0.1), u(-0.1, 0.1), u(0.05, 0.25)])
            k0 = _pose(_yaw(u(-0.5, 0.5)), [u(0.2, 0.4), u(-0.2, 0.2), 0.0])
            yaw = u(0, 2 * np.pi)              # pour from any side of the cup
            tilt = u(1.0, 1.4)
            Rk = _yaw(yaw) @ rotation_about([0, 1, 0], tilt)
            tip = np.array([0.15, 0, 0.15])
            k1 = _pose(Rk, cup1[:3, 3] + np.array([0, 0, 0.12]) - Rk @ tip)
            cup, kettle = _path(cup0, cup1, 0.0, 0.5), _path(k0, k1, 0.2, 1.0, lift=0.05)
            demos.append(_demo("pour", i, shapes, {"cup": cup, "kettle": kettle},
                               {"right_hand": _hand_on(cup, [0.04, 0, 0.05]),
                                "left_hand": _hand_on(kettle, [-0.07, 0, 0.12])}, rng, noise))
        elif style in ("unimanual", "two_tasks"):
            pl = _pose(_yaw(u(0, 2 * np.pi)), [u(-0.2, 0.0), u(-0.1, 0.1), 0.0])
            sp0 = _pose(_yaw(u(0, 2 * np.pi)), [u(0.1, 0.3), u(-0.2, 0.2), 0.0])
            R1 = pl[:3, :3] @ _yaw(u(-0.3, 0.3))
            sp1 = _pose(R1, pl[:3, 3] + np.array([0, 0, 0.016]) - R1 @ np.array([0.065, 0, 0]))
            spoon = _path(sp0, sp1, 0.1, 1.0, lift=0.08)
            poses = {"plate": _path(pl, pl, 0, 1), "spoon": spoon}
            hands = {"left_hand": _hand_on(spoon, [-0.07, 0, 0])}
            if style == "two_tasks":
                tm = _pose(_yaw(u(-0.5, 0.5)), [u(-0.5, -0.3), u(0.3, 0.5), u(0.0, 0.2)])   # on boxes of any height
                b0 = _pose(_yaw(u(0, 2 * np.pi)), [u(0.3, 0.5), u(0.3, 0.5), 0.0])
                banana = _path(b0, tm @ _pose(np.eye(3), [0, 0, 0.004]), 0.0, 0.8, lift=0.1)
                poses.update(tablemat=_path(tm, tm, 0, 1), banana=banana)
                hands["right_hand"] = _hand_on(banana, [0, 0, 0.03])
            demos.append(_demo(style, i, shapes, poses, hands, rng, noise))
        else:
            raise ValueError(f"unknown style {style!r}")
    return demos


def test_world_demos_are_valid_and_consistent():
    for style in ("place_spoon", "tray", "pour", "unimanual", "two_tasks"):
        ds = make(style, 3, seed=1)
        assert len(ds) == 3
        assert len({tuple(sorted(d.points)) for d in ds}) == 1
        assert all(np.isfinite(d.points[o]).all() for d in ds for o in d.points)
