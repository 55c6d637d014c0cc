"""Who holds an object, and the motion prior that follows: a held object moves with its hand, a released one
stays put.

Per object and frame t (before its motion from t-1 to t is chosen, :class:`.propagate.MaskPropagator`):

- **Contact** with the handpose keypoints (camera frame, (21, 3) m per hand, MediaPipe order): the hand whose
  joints come nearest to the object's current points (the model moved by its pose at t-1). A hand *takes* the
  object when a joint lies within ``held_contact_m``, the hand covers at least ``held_cover_fraction`` of the
  object's predicted silhouette (skin there, or a surface nearer than the object: a grip hides part of it) and
  its palm moves slower than ``held_take_speed_m_s`` (a grip closes as the hand slows down; a hand sliding over
  the object has not grasped it yet); it *keeps* it until every joint is farther than ``held_release_m``
  (hysteresis: fingers opening for the release do not flicker the state). A hand not found in the frame: the
  skin alone tells contact (``prop_min_matches`` skin pixels next to the silhouette, and the cover); a holder
  lost from view keeps the object, held by the skin, while skin touches it (``held_keep_lost``).
- **Prior**: held → the holding hand's rigid motion since the frame it was anchored (Kabsch of its palm
  joints: wrist and the four finger roots, which a grip does not bend, :func:`palm_motion`; the skin's motion
  without keypoints); free (every hand seen and none within ``held_contact_m``, or no joint within
  ``held_release_m`` and no skin next to it: an object moves only in a hand) → no motion. Any other candidate
  motion must beat the prior's depth score by ``held_prior_margin`` of the object's predicted silhouette pixels
  (a still spoon on a plate shows a few pixels once plate and table are excluded; a hand leaving past it must
  not drag it). A hand within the contact distance that hides too little of the object (a plate held at its
  rim), or a hand near it but not found: no prior, the best score wins, but only by ``prop_min_gain_px`` over
  staying put, or by the margin when the object shows less evidence than that where it lies (:func:`needed_gain`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from bikvil_shared.geometry import kabsch

from .settings import MaskSettings

Pose = tuple[np.ndarray, np.ndarray]        # (R (3, 3), t (3,)): frame-0 camera coordinates → frame t
PALM = (0, 5, 9, 13, 17)                     # wrist, index/middle/ring/pinky roots (MediaPipe joint order)
IDENTITY: Pose = (np.eye(3), np.zeros(3))


def compose(a: Pose, b: Pose) -> Pose:
    """The pose a ∘ b (first b, then a)."""
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def inverse(p: Pose) -> Pose:
    """The pose p⁻¹ = (Rᵀ, −Rᵀ t)."""
    return p[0].T, -p[0].T @ p[1]


def check_hands(hands: dict[str, np.ndarray] | None, T: int, where: str) -> dict[str, np.ndarray]:
    """The hand keypoints as float64 (T, 21, 3) arrays; ValueError naming the hand when the shape is wrong."""
    out = {}
    for name, J in (hands or {}).items():
        J = np.asarray(J, dtype=np.float64)
        if J.ndim != 3 or J.shape[1:] != (21, 3) or J.shape[0] != T:
            raise ValueError(f"{where}: hand keypoints {name!r} have shape {J.shape}, expected ({T}, 21, 3)")
        out[name] = J
    return out


def palm_motion(a: np.ndarray, b: np.ndarray) -> Pose | None:
    """Rigid motion (R, t) carrying the palm joints of ``a`` (21, 3) onto those of ``b`` (None when a palm
    joint is missing: NaN, or all zero)."""
    pa, pb = a[list(PALM)], b[list(PALM)]
    if not (np.isfinite(pa).all() and np.isfinite(pb).all()) or not pa.any() or not pb.any():
        return None
    return kabsch(pa, pb)


def palm_speed(a: np.ndarray, b: np.ndarray, fps: float) -> float:
    """Largest palm-joint displacement from ``a`` to ``b`` (21, 3) one frame apart, in m/s (0 when missing)."""
    d = np.linalg.norm(b[list(PALM)] - a[list(PALM)], axis=1)
    return float(d.max() * fps) if np.isfinite(d).all() and a.any() and b.any() else 0.0


def object_tree(points: np.ndarray, n: int = 2000) -> cKDTree:
    """KD-tree of an object's points (N, 3), evenly subsampled to at most ``n``, for :func:`joint_distance`."""
    return cKDTree(points[np.linspace(0, len(points) - 1, min(len(points), n)).astype(int)])


def joint_distance(J: np.ndarray, tree: cKDTree) -> float:
    """Distance (m) of the nearest finite joint of ``J`` (21, 3) to the object's points in ``tree`` (inf: none)."""
    ok = np.isfinite(J).all(axis=1) & J.any(axis=1)
    return float(tree.query(J[ok])[0].min()) if ok.any() else np.inf


def cover_fraction(depth: np.ndarray, zpred: np.ndarray, skin: np.ndarray, tol: float, min_depth: float,
                   others: np.ndarray | None = None) -> float:
    """Share of the predicted silhouette (finite ``zpred``) that something hides: skin, or an observed surface
    nearer than the object by more than ``tol`` (m), or no depth at all — but not ``others`` (H, W bool: the
    other objects' pixels; a tray carried over a table mat hides the mat, not a grip)."""
    sil = np.isfinite(zpred)
    if not sil.any():
        return 0.0
    z = depth[sil]
    hidden = skin[sil] | (z <= min_depth) | (z < zpred[sil] - tol)
    if others is not None:
        hidden &= ~others[sil]
    return float(hidden.mean())


@dataclass
class Contact:
    """An object's contact state at one frame: its holder (hand name, "skin" without keypoints, or None), the
    nearest joint's distance (m), whether it is free (no hand holds it: the stillness prior applies) and the share
    of its predicted silhouette hidden (:func:`cover_fraction`)."""

    holder: str | None
    distance: float
    untouched: bool
    cover: float = 0.0


def contact(prev_holder: str | None, points: np.ndarray, hands_t: dict[str, np.ndarray], touching_skin: bool,
            cover: float, s: MaskSettings, speed: dict[str, float] | None = None) -> Contact:
    """The object's :class:`Contact` at a frame from its current ``points`` (N, 3), the hands' joints of that
    frame ``hands_t`` (name → (21, 3), NaN when not found), whether skin lies next to its silhouette, the
    hand's ``cover`` of it (:func:`cover_fraction`) and each hand's palm speed (m/s; missing: still)."""
    tree = object_tree(points)
    dist = {h: joint_distance(J, tree) for h, J in hands_t.items()}
    near = min(dist.values()) if dist else np.inf
    seen = {h for h, d in dist.items() if np.isfinite(d)}
    if prev_holder in seen and dist[prev_holder] <= s.held_release_m:
        return Contact(prev_holder, near, False, cover)
    speed = speed or {}
    take = [h for h in seen if dist[h] <= s.held_contact_m and speed.get(h, 0.0) <= s.held_take_speed_m_s]
    if take and cover >= s.held_cover_fraction:
        return Contact(min(take, key=dist.get), near, False, cover)
    all_seen = bool(hands_t) and len(seen) == len(hands_t)
    if s.held_keep_lost and prev_holder is not None and prev_holder not in seen and touching_skin and not all_seen:
        return Contact("skin", near, False, cover)      # its holder lost from view: the skin next to it holds it
    if not all_seen and touching_skin and cover >= s.held_cover_fraction:
        return Contact("skin", near, False, cover)      # a hand not found: the skin's own motion is the hand's
    # free: every hand seen and none within the contact distance, or nothing near it (no joint, no skin); a
    # hand touching it without hiding enough of it (a plate held at its rim) gives no prior either way
    untouched = (all_seen and near > s.held_contact_m) or (not touching_skin and near > s.held_release_m)
    return Contact(None, near, untouched, cover)


def put_down(points: np.ndarray, supports: list[np.ndarray], plane: tuple[np.ndarray, float], palm_prev: np.ndarray,
             palm_now: np.ndarray, fps: float, travelled_m: float, s: MaskSettings) -> bool:
    """Whether a held object was just put down and its hand now leaves it: it has travelled ``held_place_travel_m``
    since it was taken (a pick-up looks the same otherwise), its lowest points (the tenth nearest the table along
    the table normal n of ``plane`` = (n, offset), height h = n·x + offset) rest within ``held_support_gap_m`` of
    the table or of a ``supports`` object's points, and the holder's palm (``palm_prev`` → ``palm_now``, (21, 3)
    one frame apart) rises along n faster than ``held_leave_speed_m_s``."""
    if travelled_m < s.held_place_travel_m:
        return False
    P, Q = palm_prev[list(PALM)], palm_now[list(PALM)]
    if not (np.isfinite(P).all() and np.isfinite(Q).all()):
        return False
    n, off = plane
    if float((Q - P).mean(axis=0) @ n) * fps <= s.held_leave_speed_m_s:
        return False
    h = points @ n + off
    low = points[h <= np.quantile(h, 0.1)]
    if float(np.median(low @ n + off)) <= s.held_support_gap_m:
        return True
    for other in supports:
        if len(other) and float(np.median(cKDTree(other).query(low)[0])) <= s.held_support_gap_m:
            return True
    return False


def grip_bound(cur: np.ndarray, prior: Pose | None, holder: str | None, hands: dict, max_step_m: float
               ) -> np.ndarray | None:
    """Where the holding hand's palm motion ``prior`` puts an object's points ``cur`` (N, 3), when a hand's
    keypoints hold it (``holder`` in ``hands``; the skin alone is too vague to bound anything) and that motion
    is plausible (no point moves more than ``max_step_m``: a keypoint glitch gives no bound); else None."""
    if prior is None or holder not in hands:
        return None
    at = cur @ prior[0].T + prior[1]
    return at if np.linalg.norm(at - cur, axis=1).max() <= max_step_m else None


def slips(moved: np.ndarray, bound: np.ndarray | None, max_slip_m: float) -> bool:
    """Whether a candidate motion that puts the object's points at ``moved`` (N, 3) pulls it out of its
    holder's grip: mean distance to the grip's place ``bound`` (:func:`grip_bound`) above ``max_slip_m``."""
    return bound is not None and float(np.linalg.norm(moved - bound, axis=1).mean()) > max_slip_m


def needed_gain(still_score: float, margin: float, min_gain: float) -> float:
    """Pixels a motion must fit beyond staying put (score ``still_score``) when no prior decides: ``min_gain``,
    or ``margin`` when the object shows less than ``min_gain`` pixels of evidence where it lies (a mat at table
    height: every pixel is table, a motion fitting the pixels of a tray or hand beside it is no evidence)."""
    return margin if still_score < min_gain else min_gain


def pick(scored: list[tuple[int, Pose]], prior: int | None, margin: float, min_gain: float = 0.0) -> Pose:
    """The winning motion among ``scored`` (depth score, motion): the ``prior``'s index wins unless another
    scores more than ``margin`` above it; without a prior the best score, but no motion (:data:`IDENTITY`, when
    scored) unless the best beats it by :func:`needed_gain` (a motion needs evidence: a flat mat's depth is the
    table's, a slide of it gains a few pixels of noise)."""
    best = max(range(len(scored)), key=lambda k: (scored[k][0], scored[k][1] is IDENTITY))
    if prior is None:
        still = max((sc for sc, d in scored if d is IDENTITY), default=None)
        if still is not None and scored[best][1] is not IDENTITY and \
                scored[best][0] < still + needed_gain(still, margin, min_gain):
            return IDENTITY
        return scored[best][1]
    if best == prior:
        return scored[best][1]
    return scored[best][1] if scored[best][0] > scored[prior][0] + margin else scored[prior][1]
