"""Per-demo cache of the learner: what a step derives from one demo alone is computed once (docs/learner.md, Cache).

The learner's steps split into a *demo-local* part (resampling and smoothing, the motion-saliency flags of each
step, the grasp steps, the end poses of every object, the candidate-frame poses of every master at the end and
over time) and a *cross-demo* part (static or moving, the invariance ranking, PCA/PME of the end positions over
all demos, truncation, the VMP fits, coordination). :func:`bikvil_learner.learn` asks a :class:`LearnCache` for
every demo-local result under a key

    (step, demo key, settings key, context...)

- demo key: the demo's name and the sha256 of its arrays exactly as given (``time``, ``points``, ``hands``,
  ``canonical`` in their own dtype, and the categories); a demo replaced by new content gets a new key;
- settings key: every model setting (``Settings`` without ``service``): another threshold invalidates everything;
- context: what else the result depends on, e.g. the fingerprint of the canonical shape a frame is defined on
  (the first demo's first frame, or the given canonical shape).

A demo-local result is always computed from that demo alone, with or without a persistent cache, so a model
learned incrementally is bit for bit the model learned from scratch. Without a cache, :func:`learn` uses a
throwaway one (demo keys are then positions, nothing is hashed). :meth:`LearnCache.sweep` after a learn drops
the entries that learn did not use (demos removed or replaced, old settings): the cache holds one learn's
demo-local results, about 1 MB per demo of 4 objects × 300 points. Not thread-safe: one owner (the worker).
"""
from __future__ import annotations

import hashlib
import weakref
from collections import Counter
from dataclasses import fields, is_dataclass
from typing import Any, Callable, Hashable, TypeVar

import numpy as np

from bikvil_shared.trajectory import Demo

V = TypeVar("V")


def _arrays(d: Demo) -> list[tuple[str, np.ndarray]]:
    out = [("time", d.time)]
    for group in ("points", "hands", "canonical"):
        g = getattr(d, group)
        out += [(f"{group}/{k}", g[k]) for k in sorted(g)]
    return out


def content_key(d: Demo) -> str:
    """sha256 over the demo's name, arrays (exact bytes, dtype and shape) and categories."""
    h = hashlib.sha256(f"{d.task}|{d.demo}|".encode())
    for tag, a in _arrays(d):
        a = np.ascontiguousarray(a)
        h.update(f"{tag}|{a.dtype.str}|{a.shape}|".encode())
        h.update(memoryview(a).cast("B"))
    h.update(repr(sorted(d.categories.items())).encode())
    return h.hexdigest()


def settings_key(settings: Any) -> str:
    """A fingerprint of every field of a settings dataclass (nested ones included; ``service`` left out)."""
    def walk(x: Any) -> Any:
        if is_dataclass(x):
            return tuple((f.name, walk(getattr(x, f.name))) for f in fields(x) if f.name != "service")
        return repr(x)
    return hashlib.sha256(repr(walk(settings)).encode()).hexdigest()[:32]


def array_key(*arrays: np.ndarray) -> str:
    """A fingerprint of arrays' exact contents (e.g. a canonical shape a candidate frame is defined on)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}|{a.shape}|".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()[:32]


class LearnCache:
    """Results of demo-local steps by key; ``persistent=False`` (a throwaway cache for one learn) skips hashing."""

    def __init__(self, persistent: bool = True):
        self.persistent = persistent
        self._entries: dict[Hashable, tuple[int, Any]] = {}
        self._generation = 0
        self._keys: dict[int, tuple] = {}   # id(demo) -> (ref, refs of its arrays, names, key)
        self.hits = 0
        self.misses = 0
        self.computed: Counter = Counter()   #: misses by step (the key's first element)

    def __len__(self) -> int:
        return len(self._entries)

    def demo_key(self, d: Demo, index: int) -> Hashable:
        """The key of demo ``d`` at ``index`` of the learn (see the module docstring). The hash is kept per Demo
        object and its arrays, so an unchanged demo is hashed once (arrays written in place are not noticed:
        give the learner a new Demo or new arrays instead)."""
        if not self.persistent:
            return ("demo#", index)
        arrays = _arrays(d)
        if not all(isinstance(a, np.ndarray) for _, a in arrays):
            return ("uncached", object())     # not a valid trajectory: the learn will say why; never reused
        extra = (d.task, d.demo, repr(sorted(d.categories.items())), tuple(tag for tag, _ in arrays))
        memo = self._keys.get(id(d))
        if (memo is None or memo[0]() is not d or memo[2] != extra or len(memo[1]) != len(arrays)
                or any(r() is not a for r, (_, a) in zip(memo[1], arrays))):
            memo = (weakref.ref(d), [weakref.ref(a) for _, a in arrays], extra, content_key(d))
            self._keys[id(d)] = memo
        return ("demo", d.demo, memo[3])

    def nbytes(self) -> int:
        """Bytes of the numpy arrays the cache holds (what it costs in memory, roughly)."""
        def size(x: Any) -> int:
            if isinstance(x, np.ndarray):
                return x.nbytes
            if isinstance(x, dict):
                return sum(size(v) for v in x.values())
            if isinstance(x, (list, tuple)):
                return sum(size(v) for v in x)
            if is_dataclass(x):
                return sum(size(getattr(x, f.name)) for f in fields(x))
            return 0
        return sum(size(v) for _, v in self._entries.values())

    def get(self, key: Hashable, compute: Callable[[], V]) -> V:
        """The cached result for ``key``, else ``compute()`` stored under it; marks the entry used."""
        hit = self._entries.get(key)
        if hit is not None:
            self.hits += 1
            value = hit[1]
        else:
            self.misses += 1
            self.computed[key[0] if isinstance(key, tuple) and key else key] += 1
            value = compute()
        self._entries[key] = (self._generation, value)
        return value

    def sweep(self) -> int:
        """Drop the entries not used since the last sweep (call after a successful learn); returns how many."""
        old = [k for k, (g, _) in self._entries.items() if g < self._generation]
        for k in old:
            del self._entries[k]
        self._keys = {i: m for i, m in self._keys.items() if m[0]() is not None}
        self._generation += 1
        return len(old)
