"""Ground truth of a scripted demo: the learner's input in the trajectory format, plus geometry helpers.

:func:`to_demo` gives, over the task segment, every object's P candidate points and both hands' 21 joints
in the CAMERA frame (metres, OpenCV axes: x right, y down, z forward), the canonical shapes (object frame)
and the categories — exactly what perception would deliver if it were perfect.
"""
from __future__ import annotations

import numpy as np

from bikvil_shared.trajectory import Demo, validate

from .scene import SynthDemo


def segment_frames(sd: SynthDemo) -> np.ndarray:
    """Frame indices of the task segment."""
    a, b = sd.segment
    b = sd.T if b is None or b < 0 else min(b, sd.T)
    if not 0 <= a < b:
        raise ValueError(f"{sd.task}/{sd.demo}: segment {sd.segment} is empty for T={sd.T}")
    return np.arange(a, b)


def world_points(sd: SynthDemo, name: str) -> np.ndarray:
    """(T, P, 3) candidate points of object ``name`` in the world frame over all frames."""
    inst = next(o for o in sd.objects if o.name == name)
    P = sd.poses[name]
    return np.einsum("tij,pj->tpi", P[:, :3, :3], inst.points) + P[:, None, :3, 3]


def anchor_track(sd: SynthDemo, name: str, anchor: str) -> np.ndarray:
    """(T, 3) world trajectory of a named anchor point of object ``name``."""
    inst = next(o for o in sd.objects if o.name == name)
    P = sd.poses[name]
    return P[:, :3, :3] @ inst.anchors[anchor] + P[:, :3, 3]


def to_camera(sd: SynthDemo, x: np.ndarray) -> np.ndarray:
    """World points (..., 3) to the camera frame."""
    W = sd.camera.world_to_cam
    return x @ W[:3, :3].T + W[:3, 3]


def _resample(t_src: np.ndarray, x: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    flat = x.reshape(len(t_src), -1)
    out = np.stack([np.interp(t_dst, t_src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(len(t_dst), *x.shape[1:])


def to_demo(sd: SynthDemo, T: int | None = None) -> Demo:
    """The demo's ground-truth trajectories (camera frame) over the task segment, resampled to T steps if given."""
    f = segment_frames(sd)
    t = f / sd.fps
    t_out = t if T is None else np.linspace(t[0], t[-1], int(T))
    if T is not None and T < 2:
        raise ValueError(f"to_demo: T must be at least 2, got {T}")
    points, canonical, cats = {}, {}, {}
    for o in sd.objects:
        x = to_camera(sd, world_points(sd, o.name)[f])
        points[o.name] = (x if T is None else _resample(t, x, t_out)).astype(np.float32)
        canonical[o.name] = o.canonical.astype(np.float32)
        cats[o.name] = o.category
    hands = {}
    for h, J in sd.hands.items():
        x = to_camera(sd, J[f])
        hands[h] = (x if T is None else _resample(t, x, t_out)).astype(np.float32)
    d = Demo(task=sd.task, demo=sd.demo, time=t_out - t_out[0], points=points, hands=hands,
             canonical=canonical, categories=cats)
    return validate(d, f"synthetic {sd.task}/{sd.demo}")


def final_distance(sd: SynthDemo, a: tuple[str, str], b: tuple[str, str]) -> float:
    """Distance (m) at the segment's last frame between anchor a = (object, anchor) and anchor b."""
    k = segment_frames(sd)[-1]
    return float(np.linalg.norm(anchor_track(sd, *a)[k] - anchor_track(sd, *b)[k]))
