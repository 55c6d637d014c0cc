"""Check a task's demos against each other and resample every task segment to ``steps`` time steps.

Result: :class:`Prepared`, arrays stacked over demos — objects ``(N, T, P, 3)``, hands ``(N, T, 21, 3)`` —
with each object's canonical shape (given, else the first demo's first frame) and spatial scale s
(object: diameter of the canonical shape; hand: ``hand_scale_factor`` × its diameter). What one demo gives alone
(:func:`prepare_one`: its checks, resampling, gap filling, hand diameters) is a :class:`DemoPrep`; the learner
caches it per demo (:mod:`bikvil_learner.cache`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from bikvil_proto.demo import HAND_NAMES
from bikvil_shared.trajectory import Demo, TrajectoryError, validate

from .settings import LearnerError, PreprocessSettings


@dataclass
class Prepared:
    task: str
    demos: list[str]
    objects: list[str]
    points: dict[str, np.ndarray]           # object -> (N, T, P, 3)
    hands: dict[str, np.ndarray]            # hand -> (N, T, 21, 3), gaps filled
    canonical: dict[str, np.ndarray]        # object -> (P, 3), centred
    scale: dict[str, float]                 # object or hand -> s (m)
    categories: dict[str, str] = field(default_factory=dict)
    durations: list[float] = field(default_factory=list)

    @property
    def n_demos(self) -> int:
        return len(self.demos)

    @property
    def steps(self) -> int:
        return next(iter(self.points.values())).shape[1]


@dataclass
class DemoPrep:
    """One demo resampled to the common number of steps T (what preprocessing derives from it alone)."""

    points: dict[str, np.ndarray]           # object -> (T, P, 3)
    hands: dict[str, np.ndarray]            # hand -> (T, 21, 3), gaps filled
    start: dict[str, np.ndarray]            # object -> (P, 3) its resampled first step (a canonical shape)
    hand_diameters: dict[str, list[float]]  # hand -> diameters (m) at steps 0, T // 2, T − 1
    duration: float                         # seconds of the task segment


def resample(time: np.ndarray, x: np.ndarray, steps: int) -> np.ndarray:
    """Linear resampling of ``x`` (T, ...) sampled at ``time`` onto ``steps`` equidistant times."""
    t = np.asarray(time, dtype=np.float64)
    q = np.linspace(t[0], t[-1], steps)
    i1 = np.clip(np.searchsorted(t, q, side="right"), 1, len(t) - 1)
    i0 = i1 - 1
    a = ((q - t[i0]) / (t[i1] - t[i0])).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[i0] * (1.0 - a) + x[i1] * a


def fill_gaps(time: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Fill NaN joints of a hand (T, 21, 3) by linear interpolation in time (held at the ends).

    A joint never seen is placed at the mean of the joints seen in that step.
    """
    h = np.array(h, dtype=np.float64)
    ok = np.isfinite(h).all(axis=2)                     # (T, J)
    for j in range(h.shape[1]):
        if ok[:, j].all() or not ok[:, j].any():
            continue
        for k in range(3):
            h[:, j, k] = np.interp(time, time[ok[:, j]], h[ok[:, j], j, k])
    never = ~ok.any(axis=0)
    if never.any():
        seen = h[:, ~never]
        rows = np.isfinite(seen).all(axis=(1, 2))
        mean = np.nanmean(seen, axis=1)
        if not rows.all():
            for k in range(3):
                mean[:, k] = np.interp(time, time[rows], mean[rows, k])
        h[:, never] = mean[:, None, :]
    return h


def diameter(x: np.ndarray, max_points: int = 600) -> float:
    """Largest distance between two points of the cloud (subsampled beyond ``max_points``).

    The farthest pair is found on squared distances from one matrix product, then measured directly.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) > max_points:
        x = x[np.linspace(0, len(x) - 1, max_points).astype(int)]
    c = x - x.mean(axis=0)
    sq = (c * c).sum(axis=1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * (c @ c.T)
    i, j = np.unravel_index(int(np.argmax(d2)), d2.shape)
    return float(max(np.linalg.norm(x[i] - x[j]), 1e-6))


def prepare_one(d: Demo, label: str, st: PreprocessSettings) -> DemoPrep:
    """Check one demo alone and resample it to ``st.steps``; :class:`LearnerError` naming ``label`` and the key."""
    for name in d.hands:
        if name not in HAND_NAMES:
            raise LearnerError(f"{label}: hands/{name}: unknown hand {name!r}; hands are named "
                               f"{' and '.join(HAND_NAMES)}")
    try:
        validate(d, label)
    except TrajectoryError as e:
        raise LearnerError(str(e)) from None
    T = st.steps
    points = {o: resample(d.time, np.asarray(p, np.float64), T) for o, p in sorted(d.points.items())}
    hands: dict[str, np.ndarray] = {}
    for h in sorted(d.hands):
        raw = np.asarray(d.hands[h], np.float64)
        missing = float((~np.isfinite(raw).all(axis=2)).all(axis=1).mean())
        if missing > st.max_hand_missing:
            raise LearnerError(f"demo {d.demo!r}: hands/{h}: hand missing in {missing:.0%} of the steps "
                               f"(more than {st.max_hand_missing:.0%})")
        hands[h] = resample(d.time, fill_gaps(np.asarray(d.time, np.float64), raw), T)
    return DemoPrep(points=points, hands=hands, start={o: p[0].copy() for o, p in points.items()},
                    hand_diameters={h: [diameter(x[t]) for t in (0, T // 2, T - 1)] for h, x in hands.items()},
                    duration=float(d.time[-1] - d.time[0]))


def prepare(demos: list[Demo], settings: PreprocessSettings | None = None,
            one: Callable[[int, Demo, str], DemoPrep] | None = None) -> Prepared:
    """Validate ``demos`` (each alone and against the first) and resample; raise :class:`LearnerError`.

    ``one(index, demo, label)`` gives a demo's :class:`DemoPrep` (default :func:`prepare_one`; the learner passes a
    cached one that also smooths the trajectories). Afterwards each DemoPrep's arrays are views of the stacked
    arrays of the result (one copy in memory): neither is written in place.
    """
    st = settings or PreprocessSettings()
    one = one or (lambda i, d, label: prepare_one(d, label, st))
    if not isinstance(demos, (list, tuple)) or len(demos) < max(1, st.min_demos):
        n = len(demos) if isinstance(demos, (list, tuple)) else 0
        raise LearnerError(f"need at least {max(1, st.min_demos)} demo(s), got {n}")
    if st.steps < 3:
        raise LearnerError(f"settings: preprocess.steps must be >= 3, got {st.steps}")
    names: list[str] = []
    preps: list[DemoPrep] = []
    for i, d in enumerate(demos):
        if not isinstance(d, Demo):
            raise LearnerError(f"demo #{i}: expected a bikvil_shared.trajectory.Demo, got {type(d).__name__}")
        label = f"demo {d.demo!r}" if isinstance(d.demo, str) else f"demo #{i}"
        preps.append(one(i, d, label))
        if d.demo in names:
            raise LearnerError(f"{label}: meta: demo name used twice in this task")
        names.append(d.demo)
    first = demos[0]
    objects = sorted(first.points)
    for o in objects:
        if o.startswith("virtual_"):
            raise LearnerError(f"demo {first.demo!r}: points/{o}: object names starting with 'virtual_' are "
                               "reserved for the learner's virtual objects")
    hands = sorted(first.hands)
    for d in demos[1:]:
        label = f"demo {d.demo!r}"
        if d.task != first.task:
            raise LearnerError(f"{label}: meta: task {d.task!r} differs from {first.task!r} of demo {first.demo!r}")
        for o in sorted(set(objects) ^ set(d.points)):
            has = d.demo if o in d.points else first.demo
            raise LearnerError(f"{label}: points/{o}: object present in demo {has!r} only "
                               "(every demo of a task must show the same objects)")
        for o in objects:
            if d.points[o].shape[1] != first.points[o].shape[1]:
                raise LearnerError(f"{label}: points/{o}: {d.points[o].shape[1]} points but demo {first.demo!r} "
                                   f"has {first.points[o].shape[1]} (point i must be the same physical point)")
        for h in sorted(set(hands) ^ set(d.hands)):
            has = d.demo if h in d.hands else first.demo
            raise LearnerError(f"{label}: hands/{h}: hand present in demo {has!r} only "
                               "(every demo of a task must show the same hands)")

    points = {o: np.stack([p.points[o] for p in preps]) for o in objects}
    hand_arr = {h: np.stack([p.hands[h] for p in preps]) for h in hands}
    for n, p in enumerate(preps):   # one copy in memory: each demo's arrays become views of the stacked ones
        p.points = {o: points[o][n] for o in objects}
        p.hands = {h: hand_arr[h][n] for h in hands}
    canonical: dict[str, np.ndarray] = {}
    for o in objects:
        given = next((d.canonical[o] for d in demos if o in d.canonical), None)
        c = np.asarray(given if given is not None else preps[0].start[o], np.float64)
        canonical[o] = c - c.mean(axis=0)
    scale = {o: diameter(canonical[o]) for o in objects}
    for h in hands:
        scale[h] = st.hand_scale_factor * float(np.median([x for p in preps for x in p.hand_diameters[h]]))
    cats: dict[str, str] = {}
    for d in demos:
        for o, c in d.categories.items():
            cats.setdefault(o, c)
    return Prepared(task=first.task, demos=names, objects=objects, points=points, hands=hand_arr,
                    canonical=canonical, scale=scale, categories=cats, durations=[p.duration for p in preps])
