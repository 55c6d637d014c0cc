"""Geometric constraints of the task model as residuals in world coordinates.

A master's local frame (R, o) is rebuilt each cycle from the master's observed points by Kabsch:
Y_neighbours ≈ R·local_coords + o. A constraint's geometry lives in that frame; for keypoint x (world)
with local coordinates x̄ = Rᵀ(x − o) the residuals (local frame, then rotated to the world) are

    p2p  e = x̄ − c                      p2l  e = (I − uuᵀ)(x̄ − c)      p2P  e = nnᵀ(x̄ − c)
    p2c  e = x̄ − γ(s*)  (closest point of the polyline γ)
    p2S  e = x̄ − σ(u*, v*) (closest point of the sampled surface, triangles of its grid)

``projector`` gives the directions the constraint fixes (I for p2p/p2c/p2S, I − uuᵀ, nnᵀ), used to
weight the constrained and the free directions of the task differently.
"""
from __future__ import annotations

import numpy as np

from bikvil_proto.model import Constraint, LocalFrame


def kabsch_fast(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unweighted Kabsch for (N, 3) point sets: (R, t) minimising Σ‖R src_i + t − dst_i‖² (a lean version of
    ``bikvil_shared.geometry.kabsch`` for the control cycle)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    R = Vt.T @ U.T
    if np.linalg.det(R) < 0:
        Vt = Vt.copy()
        Vt[2] *= -1
        R = Vt.T @ U.T
    return R, cd - R @ cs


class ConstraintError(ValueError):
    """A constraint whose geometry is missing or malformed."""


def frame_pose(frame: LocalFrame, master_points: np.ndarray, local_coords: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """(R, o) of ``frame`` on the master's current points (P, 3)."""
    lc = frame.local_coords.to_numpy() if local_coords is None else local_coords
    nb = np.asarray(frame.neighbours, dtype=int)
    if nb.size and (nb.max() >= len(master_points) or nb.min() < 0):
        raise ConstraintError(f"frame {frame.index} on {frame.master!r}: neighbour index {int(nb.max())} "
                              f"outside the master's {len(master_points)} points")
    return kabsch_fast(lc, master_points[nb])


def _vec(geom: dict, key: str, ctype: str) -> np.ndarray:
    if key not in geom:
        raise ConstraintError(f"{ctype} constraint: geometry needs {key!r} (has {sorted(geom)})")
    v = np.asarray(geom[key], dtype=float)
    if v.shape != (3,):
        raise ConstraintError(f"{ctype} constraint: geometry.{key} must be 3 numbers, got shape {v.shape}")
    return v


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = np.linalg.norm(v)
    if n < 1e-9:
        raise ConstraintError(f"{what} has zero length")
    return v / n


def closest_on_polyline(x: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Closest point to x on the polyline through ``pts`` (M, 3)."""
    if len(pts) == 1:
        return pts[0]
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", x - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    c = a + t[:, None] * ab
    return c[np.argmin(np.einsum("ij,ij->i", x - c, x - c))]


def _closest_on_triangles(x: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Closest point to x on a set of triangles (approximate: projection clamped to barycentric range)."""
    ab, ac = B - A, C - A
    n = np.cross(ab, ac)
    nn = np.maximum(np.einsum("ij,ij->i", n, n), 1e-18)
    ap = x - A
    # barycentric coordinates of the projection onto each triangle's plane
    v = np.einsum("ij,ij->i", np.cross(ap, ac), n) / nn
    w = np.einsum("ij,ij->i", np.cross(ab, ap), n) / nn
    v, w = np.clip(v, 0, 1), np.clip(w, 0, 1)
    s = v + w
    over = s > 1
    v[over], w[over] = v[over] / s[over], w[over] / s[over]
    p = A + v[:, None] * ab + w[:, None] * ac
    return p[np.argmin(np.einsum("ij,ij->i", x - p, x - p))]


class LocalConstraint:
    """A constraint parsed once: geometry arrays in the local frame, projector, closest-point function."""

    def __init__(self, c: Constraint):
        self.msg = c
        self.type = c.type
        g = c.geometry or {}
        t = c.type
        self.P = np.eye(3)
        self.anchor = np.zeros(3)
        self.curve = None
        self.tris = None
        if t == "p2p":
            self.anchor = _vec(g, "target", t)
        elif t == "p2l":
            self.anchor = _vec(g, "point", t)
            u = _unit(_vec(g, "direction", t), "p2l direction")
            self.P = np.eye(3) - np.outer(u, u)
        elif t == "p2P":
            self.anchor = _vec(g, "point", t)
            n = _unit(_vec(g, "normal", t), "p2P normal")
            self.P = np.outer(n, n)
        elif t == "p2c":
            pts = np.asarray(g.get("curve", []), dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
                raise ConstraintError(f"p2c constraint: geometry.curve must be (M, 3) points, got {pts.shape}")
            self.curve = pts
            self.anchor = pts[len(pts) // 2]
        elif t == "p2S":
            pts = np.asarray(g.get("surface", []), dtype=float)
            grid = g.get("grid", [])
            if pts.ndim != 2 or pts.shape[1] != 3 or len(grid) != 2 or grid[0] * grid[1] != len(pts) \
                    or min(grid) < 2:
                raise ConstraintError(f"p2S constraint: geometry.surface must be nu·nv points with grid [nu, nv] "
                                      f"(nu, nv ≥ 2); got {pts.shape} and grid {grid}")
            nu, nv = int(grid[0]), int(grid[1])
            S = pts.reshape(nu, nv, 3)
            a, b, c_, d = S[:-1, :-1], S[1:, :-1], S[1:, 1:], S[:-1, 1:]
            A = np.concatenate([a, a]).reshape(-1, 3)
            B = np.concatenate([b, c_]).reshape(-1, 3)
            C = np.concatenate([c_, d]).reshape(-1, 3)
            self.tris = (A, B, C)
            self.anchor = S[nu // 2, nv // 2]
        elif t == "pose":
            self.anchor = _vec(g, "position", t)
            rot = np.asarray(g.get("rotation", np.eye(3).ravel()), dtype=float)
            if rot.size != 9:
                raise ConstraintError(f"pose constraint: geometry.rotation must be 9 numbers, got {rot.size}")
            self.rotation = rot.reshape(3, 3)
        else:
            raise ConstraintError(f"unknown constraint type {t!r}")

    def closest(self, xl: np.ndarray) -> np.ndarray:
        """The point of the constraint manifold closest to the local point ``xl``."""
        t = self.type
        if t in ("p2p", "pose"):
            return self.anchor
        if t in ("p2l", "p2P"):
            return xl - self.P @ (xl - self.anchor)
        if t == "p2c":
            return closest_on_polyline(xl, self.curve)
        return _closest_on_triangles(xl, *self.tris)

    def residual(self, xl: np.ndarray) -> np.ndarray:
        """Constraint residual e (local frame) of the local point ``xl``."""
        return xl - self.closest(xl)
