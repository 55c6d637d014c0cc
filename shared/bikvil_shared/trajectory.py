"""The trajectory format: one ``.npz`` per demo, the learner's input.

Keys (exactly these):

- ``time`` (T,) float seconds, strictly increasing
- ``points/<object>`` (T, P, 3) float32 metres, camera frame; point i is the same physical
  point of that object in every demo of a task
- ``hands/left_hand``, ``hands/right_hand`` (T, 21, 3) float32, MANO joint order; absent when
  the hand is not in the demo; NaN rows where the hand was not detected
- ``canonical/<object>`` (P, 3) optional canonical shape
- ``meta`` 0-d string array holding JSON ``{"task", "demo", "categories": {object: category}}``

:func:`load` validates and raises :class:`TrajectoryError` naming the file, key and problem.
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bikvil_proto import NDArray
from bikvil_proto.demo import HAND_NAMES, DemoTrajectory

from .topics import check_name

N_HAND_JOINTS = 21
#: |coordinate| beyond this many metres is rejected as a unit error (mm instead of m)
MAX_ABS_METRES = 50.0


class TrajectoryError(ValueError):
    """A trajectory that is not valid; the message names the source, the key and the problem."""


@dataclass
class Demo:
    """One demo's trajectories in memory (see the module docstring for shapes and units)."""

    task: str
    demo: str
    time: np.ndarray
    points: dict[str, np.ndarray]
    hands: dict[str, np.ndarray] = field(default_factory=dict)
    canonical: dict[str, np.ndarray] = field(default_factory=dict)
    categories: dict[str, str] = field(default_factory=dict)

    @property
    def T(self) -> int:
        return int(self.time.shape[0])

    def to_message(self) -> DemoTrajectory:
        f = NDArray.from_numpy
        return DemoTrajectory(
            task=self.task, demo=self.demo, time=f(self.time.astype(np.float64)),
            points={k: f(v.astype(np.float32)) for k, v in self.points.items()},
            hands={k: f(v.astype(np.float32)) for k, v in self.hands.items()},
            canonical={k: f(v.astype(np.float32)) for k, v in self.canonical.items()},
            categories=dict(self.categories))

    @classmethod
    def from_message(cls, m: DemoTrajectory) -> "Demo":
        try:
            d = cls(task=m.task, demo=m.demo, time=m.time.to_numpy(),
                    points={k: v.to_numpy() for k, v in m.points.items()},
                    hands={k: v.to_numpy() for k, v in m.hands.items()},
                    canonical={k: v.to_numpy() for k, v in m.canonical.items()},
                    categories=dict(m.categories))
        except ValueError as e:
            raise TrajectoryError(f"demo {m.task}/{m.demo}: {e}") from None
        validate(d, f"message {m.task}/{m.demo}")
        return d


def validate(d: Demo, where: str = "demo") -> Demo:
    """Check names, shapes, dtypes, finiteness and units; raise TrajectoryError naming the key."""
    def bad(key: str, msg: str) -> TrajectoryError:
        return TrajectoryError(f"{where}: {key}: {msg}")

    for kind, v in (("task", d.task), ("demo", d.demo)):
        try:
            check_name(kind, v)
        except ValueError as e:
            raise bad("meta", str(e)) from None
    t = np.asarray(d.time)
    if t.ndim != 1 or t.shape[0] < 2:
        raise bad("time", f"must have shape (T,) with T >= 2, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise bad("time", "contains NaN or infinite values")
    if np.any(np.diff(t) <= 0):
        raise bad("time", "must be strictly increasing")
    T = t.shape[0]
    if not d.points:
        raise bad("points", "no object trajectories (need at least one points/<object>)")
    for name, p in d.points.items():
        key = f"points/{name}"
        try:
            check_name("object", name)
        except ValueError as e:
            raise bad(key, str(e)) from None
        if name in HAND_NAMES:
            raise bad(key, f"{name!r} is a hand name; hands go under hands/")
        if p.ndim != 3 or p.shape[0] != T or p.shape[2] != 3 or p.shape[1] < 1:
            raise bad(key, f"must have shape (T={T}, P, 3), got {p.shape}")
        if not np.issubdtype(p.dtype, np.floating):
            raise bad(key, f"must be float, got {p.dtype}")
        if not np.all(np.isfinite(p)):
            n = int((~np.isfinite(p)).any(axis=2).sum())
            raise bad(key, f"{n} point samples are NaN or infinite (object points must be complete)")
        if np.abs(p).max() > MAX_ABS_METRES:
            raise bad(key, f"coordinates up to {np.abs(p).max():.1f}: expected metres (is it millimetres?)")
    for name, h in d.hands.items():
        key = f"hands/{name}"
        if name not in HAND_NAMES:
            raise bad(key, f"unknown hand {name!r}; hands are named {' and '.join(HAND_NAMES)}")
        if h.ndim != 3 or h.shape != (T, N_HAND_JOINTS, 3):
            raise bad(key, f"must have shape (T={T}, 21, 3), got {h.shape}")
        if not np.issubdtype(h.dtype, np.floating):
            raise bad(key, f"must be float, got {h.dtype}")
        if np.isinf(h).any():
            raise bad(key, "contains infinite values (use NaN for undetected)")
        fin = h[np.isfinite(h)]
        if fin.size and np.abs(fin).max() > MAX_ABS_METRES:
            raise bad(key, f"coordinates up to {np.abs(fin).max():.1f}: expected metres")
        if fin.size == 0:
            raise bad(key, "hand never detected (all NaN); leave the key out instead")
    for name, c in d.canonical.items():
        key = f"canonical/{name}"
        if name not in d.points:
            raise bad(key, f"canonical shape for {name!r}, which has no points/{name}")
        if c.shape != (d.points[name].shape[1], 3):
            raise bad(key, f"must have shape (P={d.points[name].shape[1]}, 3), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise bad(key, "contains NaN or infinite values")
    for name in d.categories:
        if name not in d.points:
            raise bad("meta", f"category given for {name!r}, which has no points/{name}")
    return d


def to_bytes(d: Demo, where: str = "demo") -> bytes:
    """Encode ``d`` as trajectory ``.npz`` bytes (validated first)."""
    validate(d, where)
    arrays = {"time": np.asarray(d.time, dtype=np.float64)}
    for group in ("points", "hands", "canonical"):
        arrays.update({f"{group}/{k}": np.asarray(v, dtype=np.float32) for k, v in getattr(d, group).items()})
    arrays["meta"] = np.array(json.dumps({"task": d.task, "demo": d.demo, "categories": d.categories}))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def save(d: Demo, path: str | Path) -> Path:
    """Write ``d`` as a trajectory ``.npz`` file."""
    path = Path(path)
    data = to_bytes(d, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def load(src: str | Path | bytes, where: str | None = None) -> Demo:
    """Read and validate a trajectory ``.npz`` from a path or bytes."""
    where = where or (str(src) if not isinstance(src, (bytes, bytearray)) else "upload")
    try:
        f = np.load(io.BytesIO(src) if isinstance(src, (bytes, bytearray)) else src, allow_pickle=False)
    except FileNotFoundError:
        raise TrajectoryError(f"{where}: no such file") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise TrajectoryError(f"{where}: not a readable .npz file ({e})") from None
    if not hasattr(f, "files"):
        raise TrajectoryError(f"{where}: a single .npy array, not an .npz archive")
    try:
        keys = set(f.files)
        for k in sorted(keys):
            head = k.split("/")[0]
            if k not in ("time", "meta") and (head not in ("points", "hands", "canonical") or k.count("/") != 1):
                raise TrajectoryError(f"{where}: {k}: unknown key (allowed: time, meta, points/<o>, hands/<h>, canonical/<o>)")
        for k in ("time", "meta"):
            if k not in keys:
                raise TrajectoryError(f"{where}: {k}: missing key")
        try:
            meta_arr = f["meta"]
            if meta_arr.shape != () or meta_arr.dtype.kind not in "US":
                raise TrajectoryError(f"{where}: meta: must be a 0-d string array holding JSON, got {meta_arr.dtype} {meta_arr.shape}")
            meta = json.loads(str(meta_arr[()]))
        except json.JSONDecodeError as e:
            raise TrajectoryError(f"{where}: meta: not valid JSON ({e})") from None
        if not isinstance(meta, dict) or not isinstance(meta.get("task"), str) or not isinstance(meta.get("demo"), str):
            raise TrajectoryError(f'{where}: meta: must be a JSON object with string "task" and "demo"')
        cats = meta.get("categories", {})
        if not isinstance(cats, dict) or not all(isinstance(v, str) for v in cats.values()):
            raise TrajectoryError(f'{where}: meta: "categories" must map object names to category strings')

        def arr(k: str) -> np.ndarray:
            try:
                return f[k]
            except ValueError as e:
                raise TrajectoryError(f"{where}: {k}: unreadable array ({e})") from None

        d = Demo(task=meta["task"], demo=meta["demo"], time=arr("time"),
                 points={k[7:]: arr(k) for k in keys if k.startswith("points/")},
                 hands={k[6:]: arr(k) for k in keys if k.startswith("hands/")},
                 canonical={k[10:]: arr(k) for k in keys if k.startswith("canonical/")},
                 categories=cats)
    finally:
        f.close()
    return validate(d, where)
