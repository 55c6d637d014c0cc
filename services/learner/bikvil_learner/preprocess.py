"""Check a task's demos against each other and resample every task segment to ``steps`` time steps.

Result: :class:`Prepared`, arrays stacked over demos — objects ``(N, T, P, 3)``, hands ``(N, T, 21, 3)`` —
with each object's canonical shape (given, else the first demo's first frame) and spatial scale s
(object: diameter of the canonical shape; hand: ``hand_scale_factor`` × its diameter).
"""
from __future__ import annotations

from dataclasses import dataclass, field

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
    """Largest distance between two points of the cloud (subsampled beyond ``max_points``)."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) > max_points:
        x = x[np.linspace(0, len(x) - 1, max_points).astype(int)]
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    return float(max(d.max(), 1e-6))


def prepare(demos: list[Demo], settings: PreprocessSettings | None = None) -> Prepared:
    """Validate ``demos`` (each alone and against the first) and resample; raise :class:`LearnerError`."""
    st = settings or PreprocessSettings()
    if not isinstance(demos, (list, tuple)) or len(demos) < max(1, st.min_demos):
        n = len(demos) if isinstance(demos, (list, tuple)) else 0
        raise LearnerError(f"need at least {max(1, st.min_demos)} demo(s), got {n}")
    if st.steps < 3:
        raise LearnerError(f"settings: preprocess.steps must be >= 3, got {st.steps}")
    names: list[str] = []
    for i, d in enumerate(demos):
        if not isinstance(d, Demo):
            raise LearnerError(f"demo #{i}: expected a bikvil_shared.trajectory.Demo, got {type(d).__name__}")
        label = f"demo {d.demo!r}" if isinstance(d.demo, str) else f"demo #{i}"
        for name in d.hands:
            if name not in HAND_NAMES:
                raise LearnerError(f"{label}: hands/{name}: unknown hand {name!r}; hands are named "
                                   f"{' and '.join(HAND_NAMES)}")
        try:
            validate(d, label)
        except TrajectoryError as e:
            raise LearnerError(str(e)) from None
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

    T = st.steps
    points = {o: np.stack([resample(d.time, np.asarray(d.points[o], np.float64), T) for d in demos])
              for o in objects}
    hand_arr: dict[str, np.ndarray] = {}
    for h in hands:
        seq = []
        for d in demos:
            raw = np.asarray(d.hands[h], np.float64)
            missing = float((~np.isfinite(raw).all(axis=2)).all(axis=1).mean())
            if missing > st.max_hand_missing:
                raise LearnerError(f"demo {d.demo!r}: hands/{h}: hand missing in {missing:.0%} of the steps "
                                   f"(more than {st.max_hand_missing:.0%})")
            seq.append(resample(d.time, fill_gaps(np.asarray(d.time, np.float64), raw), T))
        hand_arr[h] = np.stack(seq)
    canonical: dict[str, np.ndarray] = {}
    for o in objects:
        given = next((d.canonical[o] for d in demos if o in d.canonical), None)
        c = np.asarray(given if given is not None else points[o][0, 0], np.float64)
        canonical[o] = c - c.mean(axis=0)
    scale = {o: diameter(canonical[o]) for o in objects}
    for h in hands:
        dia = [diameter(hand_arr[h][n, t]) for n in range(len(demos)) for t in (0, T // 2, T - 1)]
        scale[h] = st.hand_scale_factor * float(np.median(dia))
    cats: dict[str, str] = {}
    for d in demos:
        for o, c in d.categories.items():
            cats.setdefault(o, c)
    return Prepared(task=first.task, demos=names, objects=objects, points=points, hands=hand_arr,
                    canonical=canonical, scale=scale, categories=cats,
                    durations=[float(d.time[-1] - d.time[0]) for d in demos])
