"""A toy tabletop with a hand: a skin-coloured box that comes onto an object, grasps it, carries it and lets go,
with an optional sleeve (a grey arm box) running from the hand to the image border (exact renderer of scene.py)."""
from __future__ import annotations

import numpy as np

from bikvil_tracking.frames import DemoFrames

from .scene import Box, camera, render, texture

SKIN = np.array([222, 171, 138], np.uint8)       # the synthetic renderer's skin colour (0.87, 0.67, 0.54)


def skin_texture(seed: int, size: int = 32) -> np.ndarray:
    """Smooth skin: the skin colour times ±5 % noise (shading keeps hue and saturation)."""
    g = 1.0 + 0.05 * (texture(seed, size, 2.0).astype(np.float32).mean(axis=2, keepdims=True) / 127.5 - 1.0)
    return np.clip(SKIN[None, None, :] * g, 0, 255).astype(np.uint8)


def grasp_demo(T: int = 18, sleeve: bool = True, W: int = 320, H: int = 240):
    """Frames 0-4 the hand approaches from the right, 5-6 it lies on the object's right half, 7-12 hand and
    object move 5 cm left and 2 cm down the image together, 13-17 the hand leaves to the right. Returns
    (DemoFrames without masks, true ids (T, H, W): 1 object, 2 distractor, 3 hand, 4 sleeve, object Box)."""
    obj_path = np.zeros((T, 3))
    obj_path[:, :2] = [-0.02, 0.0]
    hand_path = np.zeros((T, 3))
    for t in range(T):
        a = np.clip((t - 7) / 5.0, 0, 1)                    # carried 7..12
        obj_path[t, :2] = [-0.02 - 0.05 * a, 0.02 * a]
        off = np.interp(t, [0, 5, 13, 17], [0.10, 0.025, 0.025, 0.12])
        hand_path[t, :2] = obj_path[t, :2] + [off, 0.0]
    obj = Box("cup", (0.08, 0.06), 0.05, obj_path, texture(1, 32, 1.0))
    other = Box("plate", (0.07, 0.07), 0.02, np.tile([0.07, -0.08, 0.2], (T, 1)), texture(2, 32, 1.0))
    hand = Box("hand", (0.05, 0.04), 0.062, hand_path, skin_texture(3))
    boxes = [obj, other, hand]
    if sleeve:
        arm = hand_path.copy()
        arm[:, 0] += 0.025 + 0.15                            # from the hand's right edge past the image border
        boxes.append(Box("sleeve", (0.30, 0.05), 0.064, arm, texture(4, 32, 1.0) // 3 + 80))
    cam = camera(W, H, f=W * 150.0 / 160)
    rgb, depth, ids = render(boxes, cam, T)
    f = DemoFrames(task="t", demo="d0", fps=15.0, camera=cam, objects=["cup", "plate"],
                   categories={"cup": "cup", "plate": "plate"}, rgb=rgb, depth=depth, masks=None)
    return f, ids, obj
