"""Candidate local frames on a master object (K-VIL, paper §III; docs/learner.md).

A frame is centred on a candidate point c of the master: its k nearest canonical neighbours N(c) define it.
The origin is the coordinate-wise median of the ``origin_neighbours`` nearest canonical points; the frame's
canonical coordinates are L = C[N(c)] − origin (axes of the canonical shape). In a demo, the observed
neighbours Y give the frame pose by Kabsch, Y ≈ R·L + o, and any point x is expressed as x_local = Rᵀ(x − o).
Everything is batched: one SVD per (demo, step, frame), no loop over points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bikvil_shared.geometry import kabsch

from .settings import FrameSettings


@dataclass
class CandidateFrames:
    master: str
    centres: np.ndarray        # (F,) master point index at the centre of each frame
    neighbours: np.ndarray     # (F, k) master point indices
    local_coords: np.ndarray   # (F, k, 3) canonical neighbour coordinates in the frame

    def __len__(self) -> int:
        return len(self.centres)


def farthest_points(x: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` points of ``x`` (P, 3) spread by farthest-point sampling (deterministic)."""
    P = len(x)
    if n >= P:
        return np.arange(P)
    start = int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))
    idx = [start]
    d = np.linalg.norm(x - x[start], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(x - x[i], axis=1))
    return np.array(sorted(idx))


def candidate_frames(master: str, canonical: np.ndarray, st: FrameSettings | None = None,
                     centres: np.ndarray | None = None) -> CandidateFrames:
    """Candidate frames on a master with canonical shape (P, 3); ``centres`` overrides the sampling."""
    st = st or FrameSettings()
    C = np.asarray(canonical, dtype=np.float64)
    P = len(C)
    c = farthest_points(C, st.candidates) if centres is None else np.asarray(centres, dtype=int)
    k = min(st.neighbours, P)
    k0 = min(st.origin_neighbours, k)
    d = np.linalg.norm(C[c][:, None, :] - C[None, :, :], axis=-1)              # (F, P)
    nb = np.argsort(d, axis=1, kind="stable")[:, :k]                             # nearest first
    origin = np.median(C[nb[:, :k0]], axis=1)                                    # (F, 3)
    L = C[nb] - origin[:, None, :]
    if k < 3 or np.linalg.matrix_rank(L[0] - L[0].mean(axis=0), tol=1e-9) < 2:
        # too few or collinear neighbours: fall back to the whole shape (still a valid rigid frame)
        nb = np.broadcast_to(np.arange(P), (len(c), P)).copy()
        L = C[nb] - origin[:, None, :]
    return CandidateFrames(master=master, centres=c, neighbours=nb, local_coords=L)


def frame_poses(frames: CandidateFrames, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame rotations (..., F, 3, 3) and origins (..., F, 3) from master points (..., P, 3)."""
    Y = points[..., frames.neighbours, :]                                        # (..., F, k, 3)
    L = np.broadcast_to(frames.local_coords, Y.shape)
    return kabsch(L, Y)


def to_local(R: np.ndarray, o: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x_local = Rᵀ(x − o) for frames (..., F, 3, 3), (..., F, 3) and points (..., Q, 3) → (..., F, Q, 3).

    Computed as xᵀR − oᵀR, one matrix product per axis; the result is a view whose memory is laid out as
    (..., 3, Q, F) (one plane per local axis, what :func:`bikvil_learner.pce.estimate` reads).
    """
    Rp = np.moveaxis(R, -1, -3)                                   # (..., 3 (i), F, 3 (j))
    Rp = np.swapaxes(Rp, -1, -2)                                  # (..., 3 (i), 3 (j), F)
    planes = x[..., None, :, :] @ Rp                              # (..., 3, Q, F): Σ_j x_qj R_fji
    oR = np.einsum("...fj,...fji->...if", o, R)                   # (..., 3, F)
    planes -= oR[..., :, None, :]
    return np.swapaxes(np.moveaxis(planes, -3, -1), -3, -2)      # (..., F, Q, 3) view
