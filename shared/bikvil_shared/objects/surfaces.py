"""Parametric surface patches, the building blocks of the procedural objects.

Every patch maps (u, v) ∈ [0, 1]² to the object frame. A category builds an instance from a few patches whose
shape depends on drawn parameters, but whose (u, v) meaning does not: u = 0.5 on a cup wall is half way up
on every cup. Candidate points are therefore fixed (patch, u, v) triples chosen once per category on the
canonical instance, which gives dense correspondence across instances for free.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

SurfaceFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class Patch:
    """One parametric patch: ``fn(u, v) -> (N, 3)`` with its grid resolution and colour."""

    name: str
    fn: SurfaceFn
    res: tuple[int, int]             # grid size (nu, nv)
    color: tuple[float, float, float]
    wrap_v: bool = False             # v is periodic (surfaces of revolution, tubes)
    pattern: float = 0.12            # amplitude of the procedural colour texture (helps optical flow)


def lerp_profile(ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of control values ``ctrl`` (K, ...) at u ∈ [0, 1] by control index."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    x = np.clip(u, 0.0, 1.0) * (len(ctrl) - 1)
    i = np.minimum(np.floor(x).astype(int), len(ctrl) - 2)
    t = (x - i).reshape(-1, *([1] * (ctrl.ndim - 1)))
    return ctrl[i] * (1 - t) + ctrl[i + 1] * t


def catmull_rom(ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Uniform Catmull–Rom spline through control points ``ctrl`` (K, D) at u ∈ [0, 1]."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    K = len(ctrl)
    x = np.clip(u, 0.0, 1.0) * (K - 1)
    i = np.minimum(np.floor(x).astype(int), K - 2)
    t = (x - i)[:, None]
    p0 = ctrl[np.maximum(i - 1, 0)]
    p1, p2 = ctrl[i], ctrl[i + 1]
    p3 = ctrl[np.minimum(i + 2, K - 1)]
    return 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t ** 2
                  + (3 * p1 - p0 - 3 * p2 + p3) * t ** 3)


def revolution(r: np.ndarray, z: np.ndarray, r_scale_x: float = 1.0) -> SurfaceFn:
    """Surface of revolution about z: profile (r_k, z_k) by control index along u, angle 2πv.

    ``r_scale_x`` stretches the section along x (an oval body).
    """
    prof = np.stack([np.asarray(r, float), np.asarray(z, float)], axis=1)

    def fn(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        rz = lerp_profile(prof, u)
        a = 2 * np.pi * v
        return np.stack([r_scale_x * rz[:, 0] * np.cos(a), rz[:, 0] * np.sin(a), rz[:, 1]], axis=1)
    return fn


def tube(centre: np.ndarray, radius: np.ndarray, hint: np.ndarray, cap: float = 0.06) -> SurfaceFn:
    """A tube of varying radius along a Catmull–Rom centreline; ends close over the first/last ``cap`` of u.

    ``hint`` is a direction not parallel to the centreline (the section frame is built from it);
    the section can be flattened by giving ``radius`` as (K, 2) (half-widths along n1, n2).
    """
    centre = np.asarray(centre, float)
    radius = np.asarray(radius, float)
    if radius.ndim == 1:
        radius = np.stack([radius, radius], axis=1)
    hint = np.asarray(hint, float)

    def fn(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        c = catmull_rom(centre, u)
        du = 1e-3
        tan = catmull_rom(centre, np.clip(u + du, 0, 1)) - catmull_rom(centre, np.clip(u - du, 0, 1))
        tan /= np.linalg.norm(tan, axis=1, keepdims=True) + 1e-12
        n1 = np.cross(hint, tan)
        n1 /= np.linalg.norm(n1, axis=1, keepdims=True) + 1e-12
        n2 = np.cross(tan, n1)
        rr = lerp_profile(radius, u)
        end = np.clip(np.minimum(u, 1 - u) / cap, 0.0, 1.0) if cap > 0 else np.ones_like(u)
        k = np.sqrt(1 - (1 - end) ** 2)[:, None]  # round caps
        a = 2 * np.pi * v
        return c + k * (rr[:, :1] * np.cos(a)[:, None] * n1 + rr[:, 1:] * np.sin(a)[:, None] * n2)
    return fn


def ellipsoid(centre: np.ndarray, axes: np.ndarray, R: np.ndarray | None = None) -> SurfaceFn:
    """Ellipsoid with semi-axes ``axes`` (a, b, c), rotated by R, u from the +z pole to the −z pole."""
    centre = np.asarray(centre, float)
    axes = np.asarray(axes, float)
    R = np.eye(3) if R is None else np.asarray(R, float)

    def fn(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        th, ph = np.pi * u, 2 * np.pi * v
        p = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1) * axes
        return p @ R.T + centre
    return fn


_FACES = [(0, 1, 2, 1), (0, 2, 1, -1), (1, 2, 0, 1), (1, 0, 2, -1), (2, 0, 1, 1), (2, 1, 0, -1)]
_FACE_NAMES = ["+x", "-x", "+y", "-y", "+z", "-z"]


def box_patches(name: str, lo: np.ndarray, hi: np.ndarray, color, res: int = 10, pattern: float = 0.12,
                skip: tuple[str, ...] = ()) -> list[Patch]:
    """The six faces of the axis-aligned box [lo, hi] as patches named ``<name><face>`` (e.g. "top+z")."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for (n, a, b, s), fname in zip(_FACES, _FACE_NAMES):
        if fname in skip:
            continue

        def fn(u, v, n=n, a=a, b=b, s=s):
            p = np.empty((len(u), 3))
            p[:, n] = hi[n] if s > 0 else lo[n]
            p[:, a] = lo[a] + u * (hi[a] - lo[a])
            p[:, b] = lo[b] + v * (hi[b] - lo[b])
            return p
        sz = hi - lo
        ra = max(2, int(round(res * sz[a] / sz.max())) + 1)
        rb = max(2, int(round(res * sz[b] / sz.max())) + 1)
        out.append(Patch(f"{name}{fname}", fn, (ra, rb), color, pattern=pattern))
    return out


def _grid(p: Patch) -> tuple[np.ndarray, np.ndarray]:
    nu, nv = p.res
    vs = np.arange(nv) / nv if p.wrap_v else np.linspace(0, 1, nv)
    uu, vv = np.meshgrid(np.linspace(0, 1, nu), vs, indexing="ij")
    return uu.ravel(), vv.ravel()


def _cells(p: Patch, offset: int) -> np.ndarray:
    nu, nv = p.res
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv if p.wrap_v else nv - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    j1 = (j + 1) % nv
    a, b, c, d = i * nv + j, (i + 1) * nv + j, (i + 1) * nv + j1, i * nv + j1
    return np.stack([a, b, c, d], axis=1) + offset


def texture(u: np.ndarray, v: np.ndarray, seed: int) -> np.ndarray:
    """A smooth procedural texture in [-1, 1] over (u, v), fixed per patch seed (same on every instance)."""
    r = np.random.default_rng(seed)
    f = r.integers(2, 9, size=(4, 2))
    ph = r.uniform(0, 2 * np.pi, size=(4, 2))
    t = sum(np.sin(2 * np.pi * f[k, 0] * u + ph[k, 0]) * np.sin(2 * np.pi * f[k, 1] * v + ph[k, 1])
            for k in range(4))
    return np.clip(t / 2.0, -1, 1)


def build_mesh(patches: list[Patch], seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate the patches: vertices (V, 3), faces (F, 3), colours (V, 3) and cells (C, 5) = (patch, quad…)."""
    V, F, C, Q = [], [], [], []
    off = 0
    for k, p in enumerate(patches):
        u, v = _grid(p)
        V.append(p.fn(u, v))
        col = np.asarray(p.color, float)[None, :] * (1 + p.pattern * texture(u, v, seed + 7919 * k)[:, None])
        C.append(np.clip(col, 0, 1))
        q = _cells(p, off)
        Q.append(np.concatenate([np.full((len(q), 1), k), q], axis=1))
        F.append(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))
        off += len(u)
    return np.concatenate(V), np.concatenate(F), np.concatenate(C), np.concatenate(Q)


def sample_uv(patches: list[Patch], n_points: int, seed: int, n_candidates: int = 3000) -> np.ndarray:
    """Choose ``n_points`` (patch, u, v) triples spread evenly over the surface built from ``patches``.

    Area-uniform candidates over the grid cells, then farthest-point sampling (deterministic for ``seed``).
    Returns (P, 3): patch index, u, v.
    """
    rng = np.random.default_rng(seed)
    V, _, _, Q = build_mesh(patches, seed)
    a, b, c, d = (V[Q[:, k]] for k in range(1, 5))
    area = 0.5 * (np.linalg.norm(np.cross(b - a, c - a), axis=1) + np.linalg.norm(np.cross(c - a, d - a), axis=1))
    cell = rng.choice(len(Q), size=n_candidates, p=area / area.sum())
    st = rng.uniform(0.02, 0.98, size=(n_candidates, 2))
    uv = np.empty((n_candidates, 3))
    starts = np.cumsum([0] + [p.res[0] * p.res[1] for p in patches])
    for idx, (pk, qa) in enumerate(Q[cell, :2]):
        p = patches[pk]
        nv = p.res[1]
        i, j = divmod(qa - starts[pk], nv)
        uv[idx] = (pk, (i + st[idx, 0]) / (p.res[0] - 1), (j + st[idx, 1]) / (nv if p.wrap_v else nv - 1))
    X = eval_uv(patches, uv)
    chosen = [int(rng.integers(n_candidates))]
    dist = np.linalg.norm(X - X[chosen[0]], axis=1)
    for _ in range(n_points - 1):
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(X - X[k], axis=1))
    return uv[chosen]


def eval_uv(patches: list[Patch], uv: np.ndarray) -> np.ndarray:
    """Evaluate (patch, u, v) triples (N, 3) on the patches, giving (N, 3) surface points."""
    out = np.empty((len(uv), 3))
    pk = uv[:, 0].astype(int)
    for k in np.unique(pk):
        m = pk == k
        out[m] = patches[k].fn(uv[m, 1], uv[m, 2])
    return out
