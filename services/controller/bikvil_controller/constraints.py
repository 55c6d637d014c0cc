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

from bikvil_proto.model import (Constraint, LocalFrame, P2CGeometry, P2LGeometry, P2PGeometry, P2PlaneGeometry,
                                P2SGeometry, PoseGeometry)
from bikvil_shared.geometry import kabsch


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
    return kabsch(lc, master_points[nb])


def _vec(v, what: str) -> np.ndarray:
    """3 finite numbers (a Constraint built in-process is not checked by the decoder)."""
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConstraintError(f"{what} must be 3 finite numbers, got {v!r}")
    return a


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
        g = c.geometry       # typed and checked when decoded (bikvil_proto.model: finite, lengths, grid, rotation)
        self.P = np.eye(3)
        self.anchor = np.zeros(3)
        self.curve = None
        self.tris = None
        if isinstance(g, P2PGeometry):
            self.anchor = _vec(g.target, "p2p target")
        elif isinstance(g, P2LGeometry):
            self.anchor = _vec(g.point, "p2l point")
            u = _unit(_vec(g.direction, "p2l direction"), "p2l direction")
            self.P = np.eye(3) - np.outer(u, u)
        elif isinstance(g, P2PlaneGeometry):
            self.anchor = _vec(g.point, "p2P point")
            n = _unit(_vec(g.normal, "p2P normal"), "p2P normal")
            self.P = np.outer(n, n)
        elif isinstance(g, P2CGeometry):
            pts = np.asarray(g.curve, dtype=float)
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 1:
                raise ConstraintError(f"p2c constraint: geometry.curve must be (M, 3) points, got {pts.shape}")
            self.curve = pts
            self.anchor = pts[len(pts) // 2]
        elif isinstance(g, P2SGeometry):
            pts = np.asarray(g.surface, dtype=float)
            nu, nv = (int(x) for x in g.grid)
            if pts.ndim != 2 or pts.shape[1] != 3 or nu * nv != len(pts) or min(nu, nv) < 2:
                raise ConstraintError(f"p2S constraint: geometry.surface must be nu·nv points with grid [nu, nv] "
                                      f"(nu, nv ≥ 2); got {pts.shape} and grid {g.grid}")
            S = pts.reshape(nu, nv, 3)
            a, b, c_, d = S[:-1, :-1], S[1:, :-1], S[1:, 1:], S[:-1, 1:]
            A = np.concatenate([a, a]).reshape(-1, 3)
            B = np.concatenate([b, c_]).reshape(-1, 3)
            C = np.concatenate([c_, d]).reshape(-1, 3)
            self.tris = (A, B, C)
            self.anchor = S[nu // 2, nv // 2]
        elif isinstance(g, PoseGeometry):
            self.anchor = _vec(g.position, "pose position")
            rot = np.asarray(g.rotation, dtype=float)
            if rot.size != 9:
                raise ConstraintError(f"pose constraint: geometry.rotation must be 9 numbers, got {rot.size}")
            self.rotation = rot.reshape(3, 3)
        else:
            raise ConstraintError(f"unknown constraint geometry {type(g).__name__}")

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
