"""Grasp detection from relative motion saliency (paper §IV-B.2).

Per demo and step, a hand and an object are in *contact* when the smallest distance between a hand joint
and an object point is below ``contact_distance``. The grasp is *firm* when the distances d_q between the
hand's reference joint (9) and its Q nearest object points hardly change:

    c(t) = Σ_q w_q |d_q(t+1) − d_q(t)| / Σ_q w_q,   w_q = 1 / (d_q(t) + weight_offset),   firm: c(t) < change_rate.

Only steps where the object really travels (mean point speed above the saliency velocity) count, so a
hand resting beside a still object is no grasp. The hand grasps the object when the median over demos of
the fraction of such steps that are contact-and-firm exceeds ``fraction``. Each hand grasps at most one
object (the one with the largest fraction).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .saliency import Motion
from .settings import GraspSettings


@dataclass
class Grasp:
    hand: str
    obj: str
    fraction: float                 # median over demos of the grasp-step fraction
    steps: np.ndarray               # (N, T) bool, contact and firm


def grasp_steps(hand: np.ndarray, obj: np.ndarray, st: GraspSettings) -> np.ndarray:
    """Contact-and-firm steps (N, T) of a hand (N, T, 21, 3) on an object's points (N, T, P, 3)."""
    h2, o2 = (hand ** 2).sum(-1), (obj ** 2).sum(-1)
    # squared hand-point distances (T, 21, P), one demo at a time so 50 demos × 300 points stay small in memory
    contact = np.stack([(h2[n][:, :, None] + o2[n][:, None, :] - 2.0 * np.matmul(hand[n], np.swapaxes(obj[n], -1, -2)))
                        .min(axis=(1, 2)) for n in range(hand.shape[0])]) < st.contact_distance ** 2
    if not contact.any():
        return contact
    ref = hand[:, :, st.reference_joint]                                       # (N, T, 3)
    d = np.linalg.norm(obj - ref[:, :, None, :], axis=-1)                      # (N, T, P)
    q = min(st.neighbours, obj.shape[2])
    near = np.argpartition(d, q - 1, axis=2)[:, :, :q]                         # (N, T, Q)
    d_now = np.take_along_axis(d, near, axis=2)[:, :-1]
    d_next = np.take_along_axis(d[:, 1:], near[:, :-1], axis=2)
    w = 1.0 / (d_now + st.weight_offset)
    change = (w * np.abs(d_next - d_now)).sum(axis=2) / w.sum(axis=2)         # (N, T-1)
    firm = np.concatenate([change, change[:, -1:]], axis=1) < st.change_rate
    return contact & firm


def travel_steps(points: np.ndarray, velocity: float) -> np.ndarray:
    """Steps (N, T) where the object's mean point speed (central differences, no wide smoothing window whose
    edge fit would smear motion past its end) exceeds ``velocity`` m per step."""
    return np.linalg.norm(np.gradient(points, axis=1), axis=-1).mean(axis=-1) > velocity


def detect(hands: dict[str, np.ndarray], points: dict[str, np.ndarray], motion: dict[str, Motion],
           velocity: float, st: GraspSettings | None = None,
           steps: Callable[[str, str], np.ndarray] | None = None,
           travel: Callable[[str], np.ndarray] | None = None) -> list[Grasp]:
    """Grasps of each hand on moving objects; ``velocity`` = the saliency speed threshold (m per step).

    ``steps(hand, obj)`` / ``travel(obj)`` give :func:`grasp_steps` / :func:`travel_steps` (N, T) (default: computed
    from ``hands`` and ``points``; the learner passes its per-demo cache).
    """
    st = st or GraspSettings()
    steps = steps or (lambda h, o: grasp_steps(hands[h], points[o], st))
    travel = travel or (lambda o: travel_steps(points[o], velocity))
    found = []
    for h, harr in sorted(hands.items()):
        best = None
        for o in sorted(points):
            if motion[o].static:
                continue
            on, moves = steps(h, o), travel(o)
            fr = []
            for n in range(harr.shape[0]):
                if moves[n].any():
                    fr.append(on[n, moves[n]].mean())
            if not fr:
                continue
            f = float(np.median(fr))
            if f > st.fraction and (best is None or f > best.fraction):
                best = Grasp(hand=h, obj=o, fraction=f, steps=on)
        if best is not None:
            found.append(best)
    return found
