"""Candidate points in a demo's first frame: sampled in the first demo, found by descriptors in the others."""
from __future__ import annotations

import numpy as np


def sample_candidates(mask: np.ndarray, depth: np.ndarray, K: np.ndarray, n: int, seed: int = 0,
                      min_depth: float = 0.05) -> np.ndarray:
    """(n, 2) float pixel positions (u, v) inside ``mask`` with depth, spread over the object's surface by
    farthest-point sampling in 3-D (fewer when the mask has fewer pixels)."""
    v, u = np.nonzero(mask & (depth > min_depth))
    if len(v) == 0:
        return np.zeros((0, 2), np.float32)
    rng = np.random.default_rng(seed)
    if len(v) > 6000:
        keep = rng.choice(len(v), 6000, replace=False)
        v, u = v[keep], u[keep]
    z = depth[v, u]
    X = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], 1)
    n = min(n, len(v))
    chosen = [int(rng.integers(len(v)))]
    dist = np.linalg.norm(X - X[chosen[0]], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(X - X[i], axis=1))
    return np.stack([u[chosen], v[chosen]], 1).astype(np.float32)


def descriptors_at(desc: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(P, D) descriptors at the nearest pixels of ``uv`` (P, 2) (NaN rows for NaN positions)."""
    out = np.full((len(uv), desc.shape[-1]), np.nan, np.float32)
    ok = np.isfinite(uv).all(axis=1)
    H, W = desc.shape[:2]
    u = np.clip(np.round(uv[ok, 0]).astype(int), 0, W - 1)
    v = np.clip(np.round(uv[ok, 1]).astype(int), 0, H - 1)
    out[ok] = desc[v, u]
    return out


def match_in_mask(desc: np.ndarray, mask: np.ndarray, ref: np.ndarray, max_distance: float = np.inf,
                  chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Best pixel inside ``mask`` for each reference descriptor ``ref`` (P, D).

    Returns (P, 2) float (u, v) (NaN where ``ref`` is NaN or the best distance exceeds ``max_distance``) and the
    (P,) descriptor distances.
    """
    v, u = np.nonzero(mask)
    P = len(ref)
    uv = np.full((P, 2), np.nan, np.float32)
    dist = np.full(P, np.inf, np.float32)
    if len(v) == 0:
        return uv, dist
    cand = desc[v, u].astype(np.float32)
    c2 = (cand ** 2).sum(1)
    ok = np.flatnonzero(np.isfinite(ref).all(axis=1))
    for s in range(0, len(ok), chunk):
        idx = ok[s:s + chunk]
        r = ref[idx].astype(np.float32)
        d2 = c2[None, :] - 2 * r @ cand.T + (r ** 2).sum(1)[:, None]
        best = np.argmin(d2, axis=1)
        dist[idx] = np.sqrt(np.maximum(d2[np.arange(len(idx)), best], 0))
        uv[idx, 0], uv[idx, 1] = u[best], v[best]
    uv[dist > max_distance] = np.nan
    return uv, dist
