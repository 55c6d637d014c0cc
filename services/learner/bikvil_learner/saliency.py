"""Absolute motion saliency: which objects move, and their virtual objects (paper §IV-B.1).

Per demo and object, positions and velocities are Savitzky–Golay filtered over time. A step *moves* when
the mean point speed exceeds ``velocity`` or the mean offset of the points from their final position exceeds
``displacement`` × the object's extent on some axis. A demo is *fixed* for the object when fewer than
``fixed_fraction`` of its steps move; the object is *static* when at least ``static_fraction`` of the demos
are fixed. Static objects are top-level masters; every moving object gets a static virtual object
``virtual_<object>``: its point cloud at t = 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from .settings import SaliencySettings

VIRTUAL_PREFIX = "virtual_"


def virtual_name(obj: str) -> str:
    return VIRTUAL_PREFIX + obj


@lru_cache(maxsize=32)
def _sg_matrices(T: int, window: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, T) linear operators of the Savitzky–Golay position and velocity filters (edges: polynomial fit)."""
    eye = np.eye(T)
    return (savgol_filter(eye, window, order, axis=0, mode="interp"),
            savgol_filter(eye, window, order, deriv=1, axis=0, mode="interp"))


def smooth(x: np.ndarray, st: SaliencySettings, axis: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Savitzky–Golay position and velocity (per step) along ``axis``; window clamped to the length."""
    T = x.shape[axis]
    w = min(st.sg_window, T if T % 2 else T - 1)
    if w <= st.sg_order:
        return x, np.gradient(x, axis=axis)
    S, V = _sg_matrices(T, w, st.sg_order)
    xt = np.moveaxis(x, axis, 0).reshape(T, -1)
    pos = np.moveaxis((S @ xt).reshape(np.moveaxis(x, axis, 0).shape), 0, axis)
    vel = np.moveaxis((V @ xt).reshape(np.moveaxis(x, axis, 0).shape), 0, axis)
    return pos, vel


@dataclass
class Motion:
    """Saliency of one object: per demo and step whether it moves and how fast (mean point speed, m/step)."""

    moving_steps: np.ndarray    # (N, T) bool
    speed: np.ndarray           # (N, T) m per step
    fixed_demos: np.ndarray     # (N,) bool
    static: bool


def moving_steps(points: np.ndarray, st: SaliencySettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Moving steps (N, T) bool and mean point speed (N, T, m per step) of points (N, T, P, 3); each demo alone."""
    st = st or SaliencySettings()
    pos, vel = smooth(points, st, axis=1)
    speed = np.linalg.norm(vel, axis=-1).mean(axis=-1)                      # (N, T)
    offset = np.abs((pos - pos[:, -1:]).mean(axis=2))                       # (N, T, 3)
    extent = np.maximum(points.max(axis=2) - points.min(axis=2), st.min_extent)   # (N, T, 3)
    return (speed > st.velocity) | (offset > st.displacement * extent).any(axis=-1), speed


def judge(moving: np.ndarray, speed: np.ndarray, st: SaliencySettings | None = None) -> Motion:
    """The :class:`Motion` of an object from its :func:`moving_steps` over all demos."""
    st = st or SaliencySettings()
    fixed = moving.mean(axis=1) < st.fixed_fraction
    return Motion(moving_steps=moving, speed=speed, fixed_demos=fixed,
                  static=bool(fixed.mean() >= st.static_fraction))


def motion(points: np.ndarray, st: SaliencySettings | None = None) -> Motion:
    """Saliency of one object's points (N, T, P, 3)."""
    return judge(*moving_steps(points, st), st)


def saliency(points: dict[str, np.ndarray], st: SaliencySettings | None = None) -> dict[str, Motion]:
    """Motion saliency of every object (name -> (N, T, P, 3))."""
    return {o: motion(p, st) for o, p in points.items()}


def virtual_points(points: np.ndarray) -> np.ndarray:
    """A virtual object's points over time: the object's t = 0 cloud held still, (N, T, P, 3)."""
    return np.broadcast_to(points[:, :1], points.shape).copy()
