"""Keeping handedness consistent over a video (pure).

Per-frame handedness from a detector flickers (a hand seen edge-on, two hands crossing). Detections are first
linked into tracks by position — Hungarian assignment of hand centres to the tracks' last centres, gated by
``track_gate`` × image diagonal, tracks surviving ``max_gap_frames`` missed frames — and each track is then
given ONE label by a vote over all its frames, v = Σ_t [score_t · (+1 right, −1 left)
+ w_side · σ · clip((u_t − W/2) / (W/4), −1, 1)], the second term a prior from where the hand is in the image
(σ = +1 for an egocentric camera: the right hand appears on the right; −1 for a camera facing the person;
0 for none). Per-frame labels of rendered or poorly lit hands flip; the camera set-up does not.
Duplicate detections of one hand in a frame are merged first, tracks seen in fewer than ``min_track_frames``
frames dropped. Tracks are labelled strongest vote first; a track that would share a label with an already labelled track
in more than half of its frames takes the other label (two hands seen at once are a left and a right one);
frames where its label is taken are dropped (a third "hand" is a false detection).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .detect import Detection

HANDS = ("left_hand", "right_hand")


@dataclass
class Track:
    frames: dict[int, Detection] = field(default_factory=dict)
    last_centre: np.ndarray | None = None
    last_frame: int = -1

    vote: float = 0.0

    def compute_vote(self, width: int, side_sign: float, side_weight: float) -> float:
        """Positive: a right hand (see the module docstring)."""
        self.vote = sum(_side(d, width, side_sign, side_weight) for d in self.frames.values())
        return self.vote


def _side(d: Detection, width: int, side_sign: float, side_weight: float) -> float:
    """One detection's handedness evidence: positive for a right hand (label score plus side prior)."""
    v = d.score * (1.0 if d.label == "right_hand" else -1.0)
    return v + side_weight * side_sign * float(np.clip((d.centre[0] - width / 2) / (width / 4), -1.0, 1.0))


def link(per_frame: list[list[Detection]], diagonal: float, gate: float, max_gap: int, width: int = 0,
         side_sign: float = 0.0, side_weight: float = 0.0, label_penalty: float = 0.0) -> list[Track]:
    """Tracks of detections over frames (see the module docstring). With ``label_penalty`` > 0, continuing a
    track with a detection whose handedness evidence (:func:`_side`) disagrees with the track's so far costs
    that fraction of the gate extra (times the detection's evidence, capped at 1), so a track left without its
    hand does not take the other one."""
    tracks: list[Track] = []
    limit = gate * diagonal
    for t, dets in enumerate(per_frame):
        live = [k for k, tr in enumerate(tracks) if t - tr.last_frame <= max_gap + 1]
        used_d: set[int] = set()
        if live and dets:
            cost = np.array([[np.linalg.norm(d.centre - tracks[k].last_centre) for k in live] for d in dets])
            if label_penalty > 0:
                ev = np.array([_side(d, width, side_sign, side_weight) for d in dets])
                tv = np.array([tracks[k].vote for k in live])
                cost += label_penalty * limit * np.minimum(np.abs(ev), 1.0)[:, None] * ((ev[:, None] * tv[None, :]) < 0)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] <= limit:
                    tr = tracks[live[c]]
                    tr.frames[t] = dets[r]
                    tr.last_centre, tr.last_frame = dets[r].centre, t
                    tr.vote += _side(dets[r], width, side_sign, side_weight) if label_penalty > 0 else 0.0
                    used_d.add(r)
        for i, d in enumerate(dets):
            if i not in used_d:
                tracks.append(Track(frames={t: d}, last_centre=d.centre, last_frame=t,
                                    vote=_side(d, width, side_sign, side_weight) if label_penalty > 0 else 0.0))
    return tracks


def label_tracks(tracks: list[Track]) -> dict[str, dict[int, Detection]]:
    """hand name → {frame: detection} with one consistent label per track."""
    out: dict[str, dict[int, Detection]] = {h: {} for h in HANDS}
    for tr in sorted(tracks, key=lambda tr: -abs(tr.vote)):
        first = "right_hand" if tr.vote >= 0 else "left_hand"
        other = HANDS[0] if first == HANDS[1] else HANDS[1]
        clash_first = sum(1 for t in tr.frames if t in out[first])
        clash_other = sum(1 for t in tr.frames if t in out[other])
        # two hands seen at once are a left and a right one, but a few shared frames are spurious detections
        label = other if clash_first > max(clash_other, 0.5 * len(tr.frames)) else first
        for t, d in tr.frames.items():
            if t not in out[label]:
                out[label][t] = d
    return out


SIDE_SIGN = {"egocentric": 1.0, "facing": -1.0, "none": 0.0}


def same_hand(uv: np.ndarray, other: np.ndarray, fraction: float) -> bool:
    """Whether keypoints ``uv`` (21, 2) read the same hand as ``other`` (21, 2): landmarks, or the centres (a
    crop and its mirror image give the same hand with mirrored fingers), within ``fraction`` of ``uv``'s size
    (its landmark box diagonal), or ``uv``'s centre inside ``other``'s landmark box (a second, distorted reading
    of the same hand)."""
    size = float(np.linalg.norm(uv.max(axis=0) - uv.min(axis=0))) or 1.0
    c = uv.mean(axis=0)
    return bool(np.linalg.norm(uv - other, axis=1).mean() <= fraction * size
                or np.linalg.norm(c - other.mean(axis=0)) <= fraction * size
                or ((c >= other.min(axis=0)).all() and (c <= other.max(axis=0)).all()))


def drop_duplicates(dets: list[Detection], fraction: float) -> list[Detection]:
    """Keep the stronger of two detections of the same hand (:func:`same_hand`)."""
    keep: list[Detection] = []
    for d in sorted(dets, key=lambda d: -d.score):
        if not any(same_hand(d.uv, k.uv, fraction) for k in keep):
            keep.append(d)
    return keep


def consistent_hands(per_frame: list[list[Detection]], width: int, height: int, gate: float, max_gap: int,
                     side_prior: str = "egocentric", side_weight: float = 1.0, duplicate_fraction: float = 0.3,
                     min_track_frames: int = 1, label_penalty: float = 0.0) -> dict[str, dict[int, Detection]]:
    """Per hand the detection of each frame where it was seen, handedness consistent over time."""
    if side_prior not in SIDE_SIGN:
        raise ValueError(f"side_prior must be one of {', '.join(SIDE_SIGN)}, not {side_prior!r}")
    per_frame = [drop_duplicates(d, duplicate_fraction) for d in per_frame]
    tracks = [tr for tr in link(per_frame, float(np.hypot(width, height)), gate, max_gap, width,
                                SIDE_SIGN[side_prior], side_weight, label_penalty)
              if len(tr.frames) >= min_track_frames]
    for tr in tracks:
        tr.compute_vote(width, SIDE_SIGN[side_prior], side_weight)
    return label_tracks(tracks)
