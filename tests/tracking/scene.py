"""A tiny textured tabletop rendered exactly, for tracking tests that need no renderer package.

Camera looks straight down from ``height`` metres at a textured table (depth = height everywhere); each object
is a textured box whose top face lies ``h`` above the table; it moves in the table plane (translation + yaw).
Pixel colours come from the object's texture at the exact surface point (bilinear), so optical flow sees a true
rigid motion and the 3-D ground truth of any surface point is known.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo
from bikvil_tracking.frames import DemoFrames


@dataclass
class Box:
    name: str
    size: tuple[float, float]      # x, y extent (m)
    h: float                       # height of the top above the table (m)
    path: np.ndarray               # (T, 3): x, y (m, camera axes) and yaw (rad) of the centre over time
    texture: np.ndarray            # (S, S, 3) uint8 over the top face


def texture(seed: int, size: int = 128, blur: float = 1.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = rng.integers(0, 256, (size // 4, size // 4, 3)).astype(np.uint8)
    t = cv2.resize(t, (size, size), interpolation=cv2.INTER_CUBIC)
    noise = rng.integers(0, 60, (size, size, 3)).astype(np.uint8)
    return cv2.GaussianBlur(cv2.add(t, noise), (0, 0), blur)


def camera(W: int = 160, H: int = 120, f: float = 150.0) -> CameraInfo:
    return CameraInfo(width=W, height=H, fx=f, fy=f, cx=(W - 1) / 2, cy=(H - 1) / 2)


def render(boxes: list[Box], cam: CameraInfo, T: int, height: float = 0.6, table_seed: int = 99):
    """rgb (T,H,W,3), depth (T,H,W) m, masks (T,H,W) ids (1-based in list order)."""
    W, H = cam.width, cam.height
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    tab = texture(table_seed, 256, 3.0)
    rgb = np.zeros((T, H, W, 3), np.uint8)
    depth = np.zeros((T, H, W), np.float32)
    masks = np.zeros((T, H, W), np.uint8)
    for t in range(T):
        z = np.full((H, W), height)
        x, y = (u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy
        tu = ((x + 0.4) / 0.8 * 255).astype(np.float32)
        tv = ((y + 0.3) / 0.6 * 255).astype(np.float32)
        img = cv2.remap(tab, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        dep = z.copy()
        ids = np.zeros((H, W), np.uint8)
        for k, b in enumerate(boxes):
            zb = height - b.h
            xb, yb = (u - cam.cx) * zb / cam.fx, (v - cam.cy) * zb / cam.fy
            cx, cy, yaw = b.path[t]
            c, s = np.cos(yaw), np.sin(yaw)
            lx = c * (xb - cx) + s * (yb - cy)      # camera → box frame (rotate by -yaw)
            ly = -s * (xb - cx) + c * (yb - cy)
            inside = (np.abs(lx) <= b.size[0] / 2) & (np.abs(ly) <= b.size[1] / 2) & (zb < dep)
            S = b.texture.shape[0]
            mu = ((lx / b.size[0] + 0.5) * (S - 1)).astype(np.float32)
            mv = ((ly / b.size[1] + 0.5) * (S - 1)).astype(np.float32)
            tex = cv2.remap(b.texture, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            img[inside] = tex[inside]
            dep[inside] = zb
            ids[inside] = k + 1
        rgb[t], depth[t], masks[t] = img, dep.astype(np.float32), ids
    return rgb, depth, masks


def box_points(b: Box, local: np.ndarray, height: float = 0.6) -> np.ndarray:
    """(T, P, 3) camera-frame positions of points on the box top, ``local`` (P, 2) in the box frame (m)."""
    T = len(b.path)
    out = np.zeros((T, len(local), 3))
    for t in range(T):
        cx, cy, yaw = b.path[t]
        c, s = np.cos(yaw), np.sin(yaw)
        out[t, :, 0] = cx + c * local[:, 0] - s * local[:, 1]
        out[t, :, 1] = cy + s * local[:, 0] + c * local[:, 1]
        out[t, :, 2] = height - b.h
    return out


def project(X: np.ndarray, cam: CameraInfo) -> np.ndarray:
    return np.stack([X[..., 0] / X[..., 2] * cam.fx + cam.cx, X[..., 1] / X[..., 2] * cam.fy + cam.cy], -1)


def two_box_demo(T: int = 12, W: int = 160, H: int = 120, seed: int = 0, task: str = "t", demo: str = "d0",
                 with_masks: bool = True, shift: tuple[float, float] = (0.0, 0.0)):
    """A left box sliding right and turning, a right box standing still. Returns (DemoFrames, boxes)."""
    s = np.linspace(0, 1, T)
    left = Box("cup", (0.08, 0.06), 0.05, np.stack([-0.10 + 0.06 * s, 0.01 * s, 0.3 * s], 1),
               texture(seed + 1, 32, 1.0))
    right = Box("plate", (0.09, 0.09), 0.02, np.tile([0.11, 0.02, 0.1], (T, 1)), texture(seed + 2, 32, 1.0))
    for b in (left, right):
        b.path[:, 0] += shift[0]
        b.path[:, 1] += shift[1]
    cam = camera(W, H)
    rgb, depth, masks = render([left, right], cam, T)
    f = DemoFrames(task=task, demo=demo, fps=15.0, camera=cam, objects=["cup", "plate"],
                   categories={"cup": "cup", "plate": "plate"}, rgb=rgb, depth=depth,
                   masks=masks if with_masks else None)
    return f, [left, right]
