"""Procedural categorical objects with shape variation and dense correspondence.

``make_instance(category, rng, name)`` draws shape parameters and a colour, builds the coloured mesh, and
places P candidate points at fixed (patch, u, v) positions chosen once per category on its canonical
instance, so point i is the same part on every instance (see :mod:`.surfaces`). Sizes are real-world metres;
object frame z up with the bottom centre at the origin. Axis conventions: round objects on the z axis; the cup
handle, kettle spout and pan handle point along +x (kettle handle −x); spoon head, banana, cutboard, tray,
tablemat and sponge lie with their long side along x (spoon head at +x, tray handles at ±x).

>>> cup = make_instance("cup", np.random.default_rng(0), "cup")
>>> cup.points.shape, sorted(cup.parts)[:2]
((300, 3), ['body', 'bottom'])
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from . import flat, kitchen
from .instance import ObjectInstance
from .surfaces import build_mesh, eval_uv, sample_uv

#: number of candidate points per object (the reference's typical P = 300; docs/learner.md)
N_POINTS = 300

__all__ = ["ObjectInstance", "CATEGORIES", "N_POINTS", "make_instance", "canonical_instance", "spec"]


@dataclass(frozen=True)
class CategorySpec:
    """How a category is built: parameter ranges (canonical = mid-range), palette, builder, part rules."""

    name: str
    ranges: dict[str, tuple[float, float]]
    palette: tuple[tuple[float, float, float], ...]
    build: Callable
    parts: dict[str, Callable]  # name -> predicate(patch_names, u, v, canonical_points, anchors) -> mask


def _patch(prefix):
    return lambda pn, u, v, X, A: np.char.startswith(pn, prefix)


def _near(anchor, radius):
    return lambda pn, u, v, X, A: np.linalg.norm(X - A[anchor], axis=1) < radius


def _and(*ps):
    return lambda *a: np.logical_and.reduce([p(*a) for p in ps])


def _or(*ps):
    return lambda *a: np.logical_or.reduce([p(*a) for p in ps])


def _u(lo, hi):
    return lambda pn, u, v, X, A: (u >= lo) & (u <= hi)


def _top(dz=0.004):
    return lambda pn, u, v, X, A: X[:, 2] > X[:, 2].max() - dz


_CONTAINER = {"rim": _and(_patch("body"), _u(3 / 7 - 0.03, 4 / 7 + 0.03)),
              "body": _and(_patch("body"), _u(1 / 7, 3 / 7)),
              "bottom": _and(_patch("body"), _u(0, 1 / 7)),
              "centre": _and(_patch("body"), _u(6 / 7, 1))}

SPECS: dict[str, CategorySpec] = {s.name: s for s in [
    CategorySpec("cup", {"height": (0.08, 0.11), "radius": (0.034, 0.045), "taper": (0.78, 1.0),
                         "bulge": (-0.002, 0.004), "handle": (0.022, 0.032)},
                 ((0.85, 0.2, 0.15), (0.2, 0.45, 0.8), (0.95, 0.95, 0.92), (0.2, 0.6, 0.3), (0.9, 0.7, 0.1)),
                 kitchen.cup, {**_CONTAINER, "handle": _patch("handle")}),
    CategorySpec("glass", {"height": (0.10, 0.14), "radius": (0.03, 0.04), "taper": (0.7, 0.9)},
                 ((0.75, 0.85, 0.9), (0.8, 0.9, 0.8), (0.85, 0.8, 0.9)), kitchen.glass, dict(_CONTAINER)),
    CategorySpec("beer_bottle", {"height": (0.21, 0.26), "radius": (0.029, 0.034), "neck": (0.0115, 0.0135)},
                 ((0.4, 0.22, 0.05), (0.1, 0.4, 0.15), (0.3, 0.15, 0.05)), kitchen.beer_bottle,
                 {"mouth": _and(_patch("body"), _u(5 / 8, 1)), "neck": _and(_patch("body"), _u(3 / 8, 5 / 8)),
                  "body": _or(_and(_patch("body"), _u(1 / 8, 3 / 8)), _patch("label")),
                  "bottom": _and(_patch("body"), _u(0, 1 / 8))}),
    CategorySpec("kettle", {"height": (0.14, 0.19), "radius": (0.065, 0.085), "spout": (0.08, 0.11),
                            "spout_angle": (40.0, 55.0), "handle": (0.02, 0.035)},
                 ((0.75, 0.75, 0.78), (0.8, 0.15, 0.1), (0.1, 0.3, 0.6), (0.95, 0.95, 0.95)), kitchen.kettle,
                 {"spout": _and(_patch("spout"), _u(0.7, 1)), "handle": _patch("handle"),
                  "lid": _and(_patch("body"), _u(5 / 8, 1)), "body": _and(_patch("body"), _u(1 / 8, 5 / 8)),
                  "bottom": _and(_patch("body"), _u(0, 1 / 8))}),
    CategorySpec("plate", {"radius": (0.10, 0.13), "floor": (0.55, 0.7), "rim": (0.014, 0.024)},
                 ((0.95, 0.95, 0.93), (0.9, 0.85, 0.7), (0.7, 0.85, 0.95), (0.95, 0.8, 0.8)), kitchen.plate,
                 {"centre": _and(_patch("body"), _u(3 / 5, 1), _near("centre", 0.035)),
                  "rim": _and(_patch("body"), _u(2 / 5 - 0.04, 3 / 5 + 0.04)),
                  "floor": _and(_patch("body"), _u(4 / 5, 1)), "bottom": _and(_patch("body"), _u(0, 2 / 5))}),
    CategorySpec("pan", {"radius": (0.10, 0.13), "height": (0.04, 0.06), "handle": (0.15, 0.19)},
                 ((0.15, 0.15, 0.17), (0.3, 0.3, 0.32), (0.45, 0.2, 0.15)), kitchen.pan,
                 {"centre": _and(_patch("body"), _u(5 / 6, 1), _near("centre", 0.04)),
                  "rim": _and(_patch("body"), _u(3 / 6 - 0.03, 4 / 6 + 0.03)), "handle": _patch("handle"),
                  "bottom": _and(_patch("body"), _u(0, 1 / 6))}),
    CategorySpec("spoon", {"length": (0.15, 0.19), "head_length": (0.021, 0.028), "head_width": (0.014, 0.019),
                           "handle_width": (0.005, 0.0075), "rise": (0.008, 0.014)},
                 ((0.78, 0.78, 0.8), (0.65, 0.66, 0.7), (0.85, 0.75, 0.5)), kitchen.spoon,
                 {"head": _patch("head"), "handle": _patch("handle"),
                  "handle_end": _and(_patch("handle"), _u(0.75, 1)), "tip": _and(_patch("head"), lambda pn, u, v, X, A: X[:, 0] > A["head_centre"][0] + 0.012)}),
    CategorySpec("serving_tray", {"length": (0.40, 0.50), "width": (0.28, 0.34), "wall": (0.03, 0.045),
                                  "handle_rise": (0.01, 0.02)},
                 ((0.55, 0.35, 0.2), (0.2, 0.2, 0.22), (0.8, 0.8, 0.75), (0.6, 0.15, 0.15)), flat.serving_tray,
                 {"centre": _near("centre", 0.06), "handle_left": _patch("handle_left"),
                  "handle_right": _patch("handle_right"), "rim": _patch("wall")}),
    CategorySpec("tablemat", {"length": (0.40, 0.46), "width": (0.28, 0.34)},
                 ((0.2, 0.5, 0.6), (0.6, 0.3, 0.5), (0.3, 0.6, 0.3), (0.85, 0.6, 0.3)), flat.tablemat,
                 {"centre": _and(_top(), _near("centre", 0.06)), "top": _patch("mat+z")}),
    CategorySpec("potmat", {"radius": (0.085, 0.105), "thickness": (0.008, 0.012)},
                 ((0.7, 0.55, 0.35), (0.3, 0.3, 0.3), (0.7, 0.2, 0.2)), flat.potmat,
                 {"centre": _and(_top(), _near("centre", 0.04)), "top": _and(_patch("body"), _u(2 / 3, 1))}),
    CategorySpec("cutboard", {"length": (0.30, 0.38), "width": (0.20, 0.25), "thickness": (0.015, 0.02)},
                 ((0.75, 0.55, 0.3), (0.85, 0.7, 0.45), (0.9, 0.9, 0.88)), flat.cutboard,
                 {"centre": _and(_top(), _near("centre", 0.06)), "edge": _near("edge", 0.06),
                  "grasp": _near("grasp", 0.05)}),
    CategorySpec("banana", {"curvature_radius": (0.12, 0.17), "length": (0.17, 0.21), "radius": (0.015, 0.019)},
                 ((0.95, 0.85, 0.2), (0.85, 0.85, 0.25), (0.95, 0.75, 0.2)), flat.banana,
                 {"tip": _and(_patch("body"), _u(0, 0.15)), "stem": _or(_patch("stem"), _and(_patch("body"), _u(0.85, 1))),
                  "centre": _and(_patch("body"), _u(0.4, 0.6))}),
    CategorySpec("sponge", {"length": (0.09, 0.11), "width": (0.06, 0.07), "height": (0.025, 0.035)},
                 ((0.95, 0.85, 0.2), (0.95, 0.6, 0.2), (0.3, 0.5, 0.9)), flat.sponge,
                 {"bottom": _patch("scrub-z"), "top": _patch("foam+z")}),
]}

#: every object category the world can build
CATEGORIES: tuple[str, ...] = tuple(SPECS)


def spec(category: str) -> CategorySpec:
    """The category's specification; ValueError naming the known categories otherwise."""
    if category not in SPECS:
        raise ValueError(f"unknown object category {category!r}; known: {', '.join(CATEGORIES)}")
    return SPECS[category]


def _seed(category: str) -> int:
    return zlib.crc32(category.encode())


def _canonical_params(s: CategorySpec) -> dict[str, float]:
    return {k: 0.5 * (lo + hi) for k, (lo, hi) in s.ranges.items()}


@lru_cache(maxsize=None)
def _layout(category: str) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The category's fixed (patch, u, v) sample, its canonical points and part index sets."""
    s = spec(category)
    patches, anchors = s.build(_canonical_params(s), s.palette[0])
    uv = sample_uv(patches, N_POINTS, _seed(category))
    X = eval_uv(patches, uv)
    names = np.array([patches[int(k)].name for k in uv[:, 0]])
    parts = {}
    for pname, pred in s.parts.items():
        idx = np.flatnonzero(pred(names, uv[:, 1], uv[:, 2], X, anchors))
        if idx.size == 0:
            raise RuntimeError(f"category {category}: part {pname!r} holds no candidate point")
        parts[pname] = idx
    return uv, X, parts


def _instance(category: str, q: dict[str, float], color, name: str) -> ObjectInstance:
    s = spec(category)
    uv, X, parts = _layout(category)
    patches, anchors = s.build(q, color)
    V, F, C, _ = build_mesh(patches, _seed(category))
    P = eval_uv(patches, uv)
    _, canon_anchors = s.build(_canonical_params(s), s.palette[0])
    # normalise: the object rests on z = 0 (the builders already centre x, y)
    dz, cdz = V[:, 2].min(), _canonical_zmin(category)
    shift = np.array([0.0, 0.0, dz])
    anchors = {k: (v - shift if k not in _DIRECTIONS else v) for k, v in anchors.items()}
    return ObjectInstance(name=name, category=category, vertices=V - shift, faces=F.astype(np.int32),
                          colors=C, points=P - shift, canonical=X - np.array([0, 0, cdz]),
                          parts={k: v.copy() for k, v in parts.items()}, anchors=anchors, params=dict(q))


_DIRECTIONS = {"spout_dir", "rim_radius", "floor_radius"}


@lru_cache(maxsize=None)
def _canonical_zmin(category: str) -> float:
    s = spec(category)
    V, _, _, _ = build_mesh(s.build(_canonical_params(s), s.palette[0])[0], _seed(category))
    return float(V[:, 2].min())


def make_instance(category: str, rng: np.random.Generator, name: str | None = None) -> ObjectInstance:
    """A new instance of ``category`` with shape parameters and colour drawn from ``rng``."""
    s = spec(category)
    q = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in s.ranges.items()}
    base = np.asarray(s.palette[int(rng.integers(len(s.palette)))])
    color = np.clip(base * rng.uniform(0.9, 1.1, size=3), 0, 1)
    return _instance(category, q, tuple(color), name or category)


def canonical_instance(category: str, name: str | None = None) -> ObjectInstance:
    """The category's canonical instance (mid-range parameters, first palette colour)."""
    s = spec(category)
    return _instance(category, _canonical_params(s), s.palette[0], name or category)
