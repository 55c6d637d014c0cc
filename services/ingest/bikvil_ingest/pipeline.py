"""Pipeline bookkeeping (pure): which stage a demo is in, and assembling its trajectory from perception results.

A bundle demo goes accepted → tracking → handpose → trajectory → learned (or failed). Tracking and handpose run
in parallel; the stage shown is the first of them whose result is still missing. Once ObjectTracks and
HandTracks are both in, :func:`assemble` merges them into the learner's :class:`~bikvil_shared.trajectory.Demo`.
"""
from __future__ import annotations

import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.perception import HandTracks, ObjectTracks
from bikvil_shared import trajectory
from bikvil_shared.hand_tracks import keypoints_of

PERCEPTION = ("tracking", "handpose")
#: services whose Progress(stage="failed") on ``bikvil/progress/<service>/<demo>`` fails a demo
PERCEPTION_SERVICES = ("tracking", "handpose")


def waiting_stage(stages_done: list[str]) -> str | None:
    """The first perception stage still missing, or None when both results are in."""
    for s in PERCEPTION:
        if s not in stages_done:
            return s
    return None


def resample_nearest(src_t: np.ndarray, values: np.ndarray, dst_t: np.ndarray) -> np.ndarray:
    """Values at the times ``dst_t``, taking for each the sample of ``src_t`` nearest in time."""
    if src_t.shape == dst_t.shape and np.allclose(src_t, dst_t):
        return values
    idx = np.searchsorted(src_t, dst_t).clip(1, len(src_t) - 1)
    left = src_t[idx - 1]
    idx = np.where(np.abs(dst_t - left) <= np.abs(src_t[idx] - dst_t), idx - 1, idx)
    return values[idx]


def fill_point_gaps(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Complete an object's (T, P, 3) track where tracking left NaN (points lost to occlusion or missing depth).

    A point seen at some steps is interpolated linearly in time (held constant before its first and after its
    last sighting); a point never seen follows the centroid of the points that were. ValueError if the object
    was never seen at all.
    """
    p = np.array(p, dtype=np.float32, copy=True)
    ok = np.isfinite(p).all(axis=2)                      # (T, P)
    if ok.all():
        return p
    if not ok.any():
        raise ValueError("no point of the object was ever tracked")
    for i in np.flatnonzero(~ok.all(axis=0) & ok.any(axis=0)):
        v = ok[:, i]
        for d in range(3):
            p[:, i, d] = np.interp(t, t[v], p[v, i, d])
    ok = np.isfinite(p).all(axis=2)
    never = ~ok.any(axis=0)
    if never.any():
        centroid = np.nanmean(np.where(ok[..., None], p, np.nan), axis=1)   # (T, 3), every frame has a point now
        p[:, never] = centroid[:, None, :]
    return p


def assemble(task: str, demo: str, objects: ObjectTracks, hands: HandTracks | None,
             categories: dict[str, str] | None = None) -> trajectory.Demo:
    """The learner's trajectory of one demo: object points and canonical shapes from tracking, hands
    (resampled onto the tracking's time stamps when they differ) from handpose. Raises TrajectoryError
    naming the key when the result is not a valid trajectory (e.g. NaN object points)."""
    where = f"demo {task}/{demo}"
    try:
        t = objects.time.to_numpy().astype(np.float64)
        points = {}
        for k, v in objects.points.items():
            a = v.to_numpy().astype(np.float32)
            if a.ndim != 3 or a.shape[0] != t.shape[0] or a.shape[2] != 3:
                raise trajectory.TrajectoryError(f"{where}: points/{k}: shape {a.shape} does not fit {t.shape[0]} steps")
            try:
                points[k] = fill_point_gaps(t, a)
            except ValueError as e:
                raise trajectory.TrajectoryError(f"{where}: points/{k}: {e}") from None
        canonical = {k: v.to_numpy().astype(np.float32) for k, v in objects.canonical.items()}
        hand_arrays: dict[str, np.ndarray] = {}
        if hands is not None and hands.hands:
            ht = hands.time.to_numpy().astype(np.float64)
            try:
                keypoints = keypoints_of(hands)
            except ValueError as e:
                raise trajectory.TrajectoryError(f"{where}: {e}") from None
            for name, a in keypoints.items():
                a = a.astype(np.float32)
                a = resample_nearest(ht, a, t) if len(ht) > 1 else np.repeat(a, len(t), axis=0)
                if np.isfinite(a).any():  # a hand never seen is left out, as the format requires
                    hand_arrays[name] = a
    except ValueError as e:
        if isinstance(e, trajectory.TrajectoryError):
            raise
        raise trajectory.TrajectoryError(f"{where}: {e}") from None
    cats = dict(categories or {})
    cats.update(objects.categories)
    cats = {k: v for k, v in cats.items() if k in points}
    canonical = {k: v for k, v in canonical.items() if k in points}
    d = trajectory.Demo(task=task, demo=demo, time=t, points=points, hands=hand_arrays,
                        canonical=canonical, categories=cats)
    return trajectory.validate(d, where)


def hand_tracks_from_keypoints(task: str, demo: str, keypoints: dict[str, np.ndarray], indices: np.ndarray,
                               fps: float) -> HandTracks:
    """HandTracks from hand keypoints shipped with a bundle ((N, 21, 3) metres per hand), taken at the frame
    ``indices`` that were sent to perception, time = index / fps."""
    t = np.asarray(indices, dtype=np.float64) / float(fps)
    hands = {k: NDArray.from_numpy(np.asarray(v, dtype=np.float32)[indices]) for k, v in keypoints.items()}
    score = {k: NDArray.from_numpy(np.isfinite(np.asarray(v)[indices]).all(axis=(1, 2)).astype(np.float32))
             for k, v in keypoints.items()}
    return HandTracks(task=task, demo=demo, time=NDArray.from_numpy(t), hands=hands, score=score)


def learned_demos(model_demos: list[str], known: set[str]) -> set[str]:
    """Which of our demos a task model says it learned from."""
    return set(model_demos) & known
