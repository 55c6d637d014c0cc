"""Multi-view renders of a toy category ("tile": textured boxes of different sizes, one texture layout) in the
layout of bikvil_synth.multiview, made with the exact renderer of scene.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scene import Box, camera, render, texture

CANON = (0.08, 0.06)  # canonical instance size (m)


def grid_points(n: int = 6) -> np.ndarray:
    a = np.linspace(-0.4, 0.4, n)
    g = np.stack(np.meshgrid(a, a), -1).reshape(-1, 2)
    return g  # normalised box coordinates in [-0.5, 0.5]


def write_views(out: Path, category: str = "tile", n_instances: int = 2, n_views: int = 6, seed: int = 0,
                W: int = 64, H: int = 48, f: float = 70.0) -> Path:
    rng = np.random.default_rng(seed)
    tex = texture(7, 32, 1.0)
    cam = camera(W, H, f)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    pts = grid_points()
    for i in range(n_instances):
        scale = 1.0 + 0.25 * i
        size = (CANON[0] * scale, CANON[1] * (1.0 + 0.1 * i))
        for v in range(n_views):
            pose = np.array([[rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), rng.uniform(-0.6, 0.6)]])
            b = Box("x", size, 0.04, pose, tex)
            rgb, depth, masks = render([b], cam, 1)
            m = masks[0] == 1
            u, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
            zb = 0.6 - b.h
            xb, yb = (u - cam.cx) * zb / f, (vv - cam.cy) * zb / f
            cx, cy, yaw = pose[0]
            c, s = np.cos(yaw), np.sin(yaw)
            lx = c * (xb - cx) + s * (yb - cy)
            ly = -s * (xb - cx) + c * (yb - cy)
            xyz = np.stack([lx / size[0] * CANON[0], ly / size[1] * CANON[1], np.zeros_like(lx)], -1).astype(np.float32)
            xyz[~m] = np.nan
            loc = pts * np.array(size)
            wx = cx + c * loc[:, 0] - s * loc[:, 1]
            wy = cy + s * loc[:, 0] + c * loc[:, 1]
            px = np.stack([wx / zb * f + cam.cx, wy / zb * f + cam.cy], 1)
            d = out / category / f"inst{i}"
            d.mkdir(parents=True, exist_ok=True)
            np.savez(d / f"view{v:02d}.npz", rgb=rgb[0], depth=depth[0], mask=m, K=K, cam_to_obj=np.eye(4),
                     xyz_canon=xyz, points_px=px)
    return out


def instance_size(i: int) -> tuple[float, float]:
    return (CANON[0] * (1.0 + 0.25 * i), CANON[1] * (1.0 + 0.1 * i))


def tile_demo(instance: int, start: tuple[float, float, float], T: int = 6, W: int = 96, H: int = 72,
              f: float = 110.0, demo: str = "d0"):
    """A demo of one tile instance sliding from pose ``start`` (x, y, yaw); returns (DemoFrames, Box)."""
    from bikvil_tracking.frames import DemoFrames

    s = np.linspace(0, 1, T)[:, None]
    path = np.array(start)[None, :] + s * np.array([[0.02, 0.01, 0.1]])
    b = Box("tile", instance_size(instance), 0.04, path, texture(7, 32, 1.0))
    cam = camera(W, H, f)
    rgb, depth, masks = render([b], cam, T)
    return DemoFrames(task="tiles", demo=demo, fps=10.0, camera=cam, objects=["tile"], categories={"tile": "tile"},
                      rgb=rgb, depth=depth, masks=masks), b


def to_canonical(b: Box, X: np.ndarray, t: int = 0) -> np.ndarray:
    """Camera-frame points on the top of box ``b`` at time t → canonical tile coordinates (x, y) in metres."""
    cx, cy, yaw = b.path[t]
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = X[:, 0] - cx, X[:, 1] - cy
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return np.stack([lx / b.size[0] * CANON[0], ly / b.size[1] * CANON[1]], 1)
