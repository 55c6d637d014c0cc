"""Small geometry helpers shared by the learner, the controller and the synthetic world."""
from __future__ import annotations

import numpy as np


def kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform (R, t) minimising Σ w_i ‖R src_i + t − dst_i‖² (closed form by SVD).

    ``src``, ``dst``: (N, 3); also works batched as (..., N, 3), returning (..., 3, 3) and (..., 3).
    Unweighted (N, 3) sets take a lean path (the controller's cycle calls this every 10 ms).
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if weights is None and src.ndim == 2:
        cs, cd = src.mean(axis=0), dst.mean(axis=0)
        U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
        R = Vt.T @ U.T
        if np.linalg.det(R) < 0:
            Vt = Vt.copy()
            Vt[2] *= -1
            R = Vt.T @ U.T
        return R, cd - R @ cs
    if weights is None:
        w = np.full(src.shape[:-1], 1.0 / src.shape[-2])
    else:
        w = np.asarray(weights, dtype=np.float64)
        w = w / w.sum(axis=-1, keepdims=True)
    cs = np.einsum("...n,...nd->...d", w, src)
    cd = np.einsum("...n,...nd->...d", w, dst)
    H = np.swapaxes(w[..., None] * (src - cs[..., None, :]), -1, -2) @ (dst - cd[..., None, :])   # Σ w s dᵀ
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    t = cd - np.einsum("...ij,...j->...i", R, cs)
    return R, t


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about a unit ``axis`` by ``angle`` radians (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def transform(R: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Apply x ↦ R x + t to points (..., 3)."""
    return np.asarray(x) @ np.asarray(R).T + np.asarray(t)


def to_local(R: np.ndarray, o: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Express world points in a frame (R, o): x_local = Rᵀ (x − o)."""
    return (np.asarray(x) - np.asarray(o)) @ np.asarray(R)


def align_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b`` (3×3; Rodrigues about a × b)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, cos = np.cross(a, b), float(a @ b)
    sin = float(np.linalg.norm(v))
    if sin < 1e-12:
        return np.eye(3) if cos > 0 else rotation_about(np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9
                                                        else np.cross(a, [0, 1.0, 0]), np.pi)
    k = v / sin
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + sin * Kx + (1 - cos) * Kx @ Kx
