"""Pose invariance criterion: which of two moving objects is the master (paper §IV-B.3).

For every moving object l and static object s (real or virtual), the end pose of l in the frame of s is
taken in each demo (poses by Kabsch of the canonical shape onto the observed points). Its spread over the
demos gives the two normalised variabilities

    r^p_{s,l} = RMS distance of the end positions to their mean / diameter of l,
    r^o_{s,l} = RMS angle of the end rotations to their mean rotation / π.

The paper's criterion (``combine="min"``, default) is l = argmin over {r^p_{s,l}, r^o_{s,l}} for all s:

    score_l = min_s min( w_p · r^p_{s,l}, w_o · r^o_{s,l} ).

Both ratios are scale-free (diameter, π), so neither dominates by units: a plate sliding flat to the spoon
keeps r^o ≈ 0 relative to its initial state, a spoon lifted and laid down turns, a kettle tilts while the
cup stays upright. (The reference normalises differently and flipped the master in place-spoon style 2.) ``combine="sum"`` instead requires position *and* orientation to be invariant:
score_l = min_s (w_p·r^p + w_o·r^o).

Moving objects are ordered by score (ties by name): each may be the master of every object after it.
A total order makes the graph acyclic. With one demo all spreads are 0 and the order is by name.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bikvil_shared.geometry import kabsch

from .settings import InvarianceSettings


def object_poses(points: np.ndarray, canonical: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, T, 3, 3) and positions (N, T, 3) of the centred canonical shape fitted to points (N, T, P, 3)."""
    src = np.broadcast_to(canonical, points.shape)
    return kabsch(src, points)


def end_poses(end: np.ndarray, canonical: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) and positions (N, 3) of the canonical shape fitted to end points (N, P, 3)."""
    return kabsch(np.broadcast_to(canonical, end.shape), end)


def mean_rotation(R: np.ndarray) -> np.ndarray:
    """Chordal mean of rotations (n, 3, 3), projected onto SO(3)."""
    U, _, Vt = np.linalg.svd(R.mean(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle of each (…, 3, 3) rotation."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def end_variability(R_l, p_l, R_s, p_s, diameter: float) -> tuple[float, float]:
    """(r^p, r^o) of object l's end pose in the frame of s; inputs are the end poses per demo (N, 3, 3), (N, 3)."""
    R_rel = np.einsum("nji,njk->nik", R_s, R_l)
    p_rel = np.einsum("nji,nj->ni", R_s, p_l - p_s)
    rp = float(np.sqrt(((p_rel - p_rel.mean(axis=0)) ** 2).sum(axis=1).mean()) / max(diameter, 1e-9))
    Rm = mean_rotation(R_rel)
    ro = float(np.sqrt((angle(np.einsum("ji,njk->nik", Rm, R_rel)) ** 2).mean()) / np.pi)
    return rp, ro


@dataclass
class Invariance:
    order: list[str]                                   # moving objects, most invariant (master-most) first
    score: dict[str, float]
    ratios: dict[tuple[str, str], tuple[float, float]]  # (static, moving) -> (r^p, r^o)


def rank(poses: dict[str, tuple[np.ndarray, np.ndarray]], moving: list[str], static: list[str],
         diameters: dict[str, float], st: InvarianceSettings | None = None) -> Invariance:
    """Order the moving objects by the invariance criterion. ``poses[name] = (R (N,T,3,3), p (N,T,3))``; only the
    last step counts (T = 1 will do)."""
    st = st or InvarianceSettings()
    ratios: dict[tuple[str, str], tuple[float, float]] = {}
    score: dict[str, float] = {}
    for m in moving:
        Rl, pl = poses[m]
        best = np.inf
        for s in static:
            Rs, ps = poses[s]
            rp, ro = end_variability(Rl[:, -1], pl[:, -1], Rs[:, -1], ps[:, -1], diameters[m])
            ratios[(s, m)] = (rp, ro)
            wp, wo = st.position_weight * rp, st.orientation_weight * ro
            best = min(best, wp + wo if st.combine == "sum" else min(wp, wo))
        score[m] = float(best) if np.isfinite(best) else 0.0
    order = sorted(moving, key=lambda m: (round(score[m], 9), m))
    return Invariance(order=order, score=score, ratios=ratios)
