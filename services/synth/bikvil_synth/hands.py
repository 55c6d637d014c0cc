"""Left and right hand models: 21 joints in MANO/MediaPipe order, open and grasp postures, and a mesh.

Joint order: 0 wrist; 1-4 thumb (CMC, MCP, IP, tip); 5-8 index (MCP, PIP, DIP, tip); 9-12 middle; 13-16 ring;
17-20 pinky. Hand frame (origin at the wrist): x along the fingers (wrist → middle MCP), z out of the back
of the hand (the palm faces −z), y towards the thumb for the right hand; the left hand is its mirror image
(y towards the little finger). Sizes are an adult hand's (wrist to middle fingertip ≈ 0.19 m).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_JOINTS = 21
HANDS = ("left_hand", "right_hand")

#: MCP joint positions in the right-hand frame (m) and phalanx lengths (proximal, middle, distal)
_MCP = np.array([[0.088, 0.025, 0.0], [0.093, 0.004, 0.0], [0.087, -0.015, 0.0], [0.078, -0.032, 0.0]])
_PHALANX = np.array([[0.040, 0.024, 0.019], [0.045, 0.028, 0.021], [0.042, 0.027, 0.020],
                     [0.033, 0.020, 0.018]])
_SPREAD = np.deg2rad([8.0, 0.0, -8.0, -16.0])
_THUMB_CMC = np.array([0.028, 0.022, -0.010])
_THUMB_LEN = np.array([0.042, 0.032, 0.027])
_THUMB_OPEN = np.array([[0.60, 0.75, -0.25], [0.70, 0.68, -0.20], [0.78, 0.60, -0.15]])
_THUMB_GRASP = np.array([[0.60, 0.45, -0.66], [0.85, -0.15, -0.50], [0.80, -0.50, -0.30]])
#: flexion (MCP, PIP, DIP) in degrees for the open hand and the closed (power) grasp
_FLEX_OPEN = np.deg2rad([8.0, 10.0, 6.0])
_FLEX_GRASP = np.deg2rad([55.0, 70.0, 40.0])

#: where a grasped object sits in the right-hand frame (between the palm, fingers and thumb) for a power grasp
#: (closure 1), metres; a looser hold brings the object nearer the palm plane (see :func:`grasp_point`)
GRASP_POINT = np.array([0.075, 0.0, -0.035])
#: depth of the grasp point below the palm for an open hand (closure 0), metres
GRASP_DEPTH_OPEN = 0.012
SKIN = (0.87, 0.67, 0.54)


@dataclass(frozen=True)
class HandShape:
    """Per-person hand variation: an overall scale (1 = adult average)."""

    scale: float = 1.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def joints_local(side: str, closure: float, shape: HandShape = HandShape()) -> np.ndarray:
    """The 21 joints (21, 3) in the hand frame for ``closure`` in [0, 1] (0 open, 1 power grasp)."""
    if side not in HANDS:
        raise ValueError(f"unknown hand {side!r}; hands are {' and '.join(HANDS)}")
    c = float(np.clip(closure, 0.0, 1.0))
    J = np.zeros((N_JOINTS, 3))
    flex = (1 - c) * _FLEX_OPEN + c * _FLEX_GRASP
    for f in range(4):
        spread = _SPREAD[f] * (1 - 0.5 * c)
        d = np.array([np.cos(spread), np.sin(spread), 0.0])
        p = _MCP[f].copy()
        base = 5 + 4 * f
        J[base] = p
        phi = 0.0
        for k in range(3):
            phi += flex[k]
            p = p + _PHALANX[f, k] * (np.cos(phi) * d + np.sin(phi) * np.array([0, 0, -1.0]))
            J[base + k + 1] = p
    dirs = _unit((1 - c) * _THUMB_OPEN + c * _THUMB_GRASP)
    p = _THUMB_CMC.copy()
    J[1] = p
    for k in range(3):
        p = p + _THUMB_LEN[k] * dirs[k]
        J[2 + k] = p
    J *= shape.scale
    if side == "left_hand":
        J[:, 1] *= -1
    return J


def grasp_point(side: str, shape: HandShape = HandShape(), closure: float = 1.0) -> np.ndarray:
    """Where the grasped object sits in the hand frame of ``side`` for a hold of the given ``closure``."""
    c = float(np.clip(closure, 0.0, 1.0))
    g = np.array([GRASP_POINT[0], 0.0, -(GRASP_DEPTH_OPEN + c * (-GRASP_POINT[2] - GRASP_DEPTH_OPEN))]) * shape.scale
    return g * np.array([1, -1, 1]) if side == "left_hand" else g.copy()


def hand_frame(fingers: np.ndarray, palm_normal: np.ndarray) -> np.ndarray:
    """Rotation (3×3, columns x, y, z) of a hand whose fingers point along ``fingers`` and palm faces ``palm_normal``."""
    x = _unit(np.asarray(fingers, float))
    z = -np.asarray(palm_normal, float)
    z = _unit(z - x * (z @ x))
    return np.stack([x, np.cross(z, x), z], axis=1)


def place(side: str, wrist_pose: np.ndarray, closure: float, shape: HandShape = HandShape()) -> np.ndarray:
    """Joints (21, 3) in the world for a wrist pose (4×4 hand frame → world)."""
    J = joints_local(side, closure, shape)
    return J @ wrist_pose[:3, :3].T + wrist_pose[:3, 3]


def wrist_for_grasp(side: str, R_hand: np.ndarray, point: np.ndarray, shape: HandShape = HandShape(),
                    closure: float = 1.0) -> np.ndarray:
    """The wrist pose (4×4) that puts the hand's grasp point at ``point`` with orientation ``R_hand``."""
    T = np.eye(4)
    T[:3, :3] = R_hand
    T[:3, 3] = np.asarray(point, float) - R_hand @ grasp_point(side, shape, closure)
    return T


# ---------------------------------------------------------------- mesh for the renderer

#: bones drawn as capsules (joint index pairs) and their radii (m)
BONES = [(1, 2), (2, 3), (3, 4), (5, 6), (6, 7), (7, 8), (9, 10), (10, 11), (11, 12),
         (13, 14), (14, 15), (15, 16), (17, 18), (18, 19), (19, 20)]
_BONE_R = [0.0115, 0.0105, 0.0095] + [0.0092, 0.0082, 0.0074] * 2 + [0.0088, 0.0078, 0.0072, 0.0078, 0.0068, 0.0062]
_PALM_RIM = [(0, 1), (0, 17), (5, 9), (9, 13), (13, 17), (1, 5)]


def _capsule(a: np.ndarray, b: np.ndarray, r: float, n: int = 10, m: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Closed capsule mesh around segment a–b: ``n`` around, ``m`` rings per hemispherical cap."""
    ax = b - a
    L = float(np.linalg.norm(ax))
    w = ax / L if L > 1e-9 else np.array([0, 0, 1.0])
    h = np.array([1.0, 0, 0]) if abs(w[0]) < 0.9 else np.array([0, 1.0, 0])
    u = _unit(np.cross(w, h))
    v = np.cross(w, u)
    th = np.concatenate([np.linspace(-np.pi / 2, 0, m + 1), np.linspace(0, np.pi / 2, m + 1)])
    off = np.concatenate([np.zeros(m + 1), np.full(m + 1, L)])
    ph = 2 * np.pi * np.arange(n) / n
    rings = []
    for t, o in zip(th, off):
        rr, zz = r * np.cos(t), o + r * np.sin(t)
        rings.append(a + zz * w + rr * (np.cos(ph)[:, None] * u + np.sin(ph)[:, None] * v))
    V = np.concatenate(rings)
    F = []
    for i in range(len(rings) - 1):
        for j in range(n):
            p, q = i * n + j, i * n + (j + 1) % n
            F += [[p, p + n, q + n], [p, q + n, q]]
    return V, np.array(F)


def _slab(poly: np.ndarray, normal: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat slab over polygon ``poly`` (K, 3) with the given thickness along ``normal``."""
    K = len(poly)
    c = poly.mean(axis=0)
    top, bot = poly + normal * thickness / 2, poly - normal * thickness / 2
    V = np.concatenate([top, bot, [c + normal * thickness / 2, c - normal * thickness / 2]])
    F = []
    for k in range(K):
        k1 = (k + 1) % K
        F += [[2 * K, k, k1], [2 * K + 1, K + k1, K + k], [k, K + k, K + k1], [k, K + k1, k1]]
    return V, np.array(F)


def hand_mesh(joints: np.ndarray, forearm: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A skin-coloured mesh of capsules and a palm slab for 21 joints (world or camera frame).

    Returns vertices (V, 3), faces (F, 3) int32, colours (V, 3). Rows with NaN joints give an empty mesh.
    """
    J = np.asarray(joints, float)
    if J.shape != (N_JOINTS, 3):
        raise ValueError(f"hand_mesh: joints must have shape (21, 3), got {J.shape}")
    if not np.all(np.isfinite(J)):
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros((0, 3))
    parts = []
    for (i, j), r in zip(BONES, _BONE_R):
        parts.append(_capsule(J[i], J[j], r))
    for i, j in _PALM_RIM:
        parts.append(_capsule(J[i], J[j], 0.010, n=8, m=2))
    n = _unit(np.cross(J[5] - J[0], J[17] - J[0]))
    parts.append(_slab(J[[0, 1, 2, 5, 9, 13, 17]], n, 0.022))
    if forearm:
        back = J[0] - 0.11 * _unit(J[9] - J[0])
        parts.append(_capsule(back, J[0] + 0.005 * _unit(J[9] - J[0]), 0.024, n=12, m=3))
    V, F, off = [], [], 0
    for v, f in parts:
        V.append(v)
        F.append(f + off)
        off += len(v)
    V = np.concatenate(V)
    return V, np.concatenate(F).astype(np.int32), np.tile(np.asarray(SKIN), (len(V), 1))
