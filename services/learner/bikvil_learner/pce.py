"""Principal Constraint Estimation (K-VIL; docs/learner.md, PCE): geometric constraints of a slave in a master's frames.

For every candidate frame f on the master and slave point p, the N demos' end positions x_{f,p,n} (local
frame) are analysed by PCA: eigenvalues λ1 ≥ λ2 ≥ λ3, normalised spreads σ_i = √λ_i / s_slave, axes u_i.

    p2p  ‖σ‖ < 0.1                                 target = mean
    p2l  σ1 > 0.2, σ2 < 0.02                        line through the mean along u1
    p2P  σ1, σ2 > 0.2, σ3 < 0.02, σ2/σ1 > 0.3       plane through the mean with normal u3
    p2c  PME curve, curvature ∈ [0.3, 2], RMS/s < 0.08 (needs ≥ 8 demos; off-curve scatter below the p2p tolerance)
    p2S  PME surface, likewise (needs ≥ 10 demos; the reference never extracts it)

Each type needs a minimum number of demos. The slave's canonical points are clustered (average linkage at
0.4·s); per cluster and type one (frame, keypoint) is kept, the one with the smallest
spread/threshold + origin_weight·‖mean‖/s_master (small spread, close to the frame origin).
Priority: p2p 0, p2l/p2P 1, p2c/p2S 2. Unlike the reference there is no "no variation" rule: a slave that
ends at the same place in every demo keeps its p2p constraints.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

from .settings import PCESettings

PRIORITY = {"p2p": 0, "p2l": 1, "p2P": 1, "p2c": 2, "p2S": 2, "pose": 0}


@dataclass
class Found:
    """One selected constraint: ``frame`` indexes the candidate frames of the master."""

    type: str
    keypoint: int
    frame: int
    geometry: dict = field(default_factory=dict)
    spread: list = field(default_factory=list)
    score: float = 0.0

    @property
    def priority(self) -> int:
        return PRIORITY[self.type]


def covariance(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (..., 3) and sample covariance (..., 3, 3) over axis -2 of x (..., N, 3)."""
    n = x.shape[-2]
    mean = x.mean(axis=-2)
    d = x - mean[..., None, :]
    return mean, np.matmul(np.swapaxes(d, -1, -2), d) / max(n - 1, 1)


def moments(x: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Mean (..., 3) and the six sample-covariance entries (c00, c11, c22, c01, c02, c12), each (...,), over the
    axis -2 of x (..., N, 3) (cheaper than 3×3 matrix products per point; any memory layout)."""
    n = x.shape[-2]
    planes = np.moveaxis(x, (-2, -1), (0, 1))                           # (N, 3, ...) views
    mean = planes.mean(axis=0)                                           # (3, ...)
    d = planes - mean
    k = 1.0 / max(n - 1, 1)
    c = tuple(np.einsum("n...,n...->...", d[:, i], d[:, j]) * k for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2),
                                                                              (1, 2)))
    return np.moveaxis(mean, 0, -1), c


def eigvals_sym(a00, a11, a22, a01, a02, a12) -> np.ndarray:
    """Eigenvalues, descending (..., 3), of symmetric 3×3 matrices given by their six entries (..., each), in
    closed form (trigonometric method)."""
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 ** 2 + a02 ** 2 + a12 ** 2
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    sf = np.where(p > 1e-30, p, 1.0)
    b00, b11, b22, b01, b02, b12 = (a00 - q) / sf, (a11 - q) / sf, (a22 - q) / sf, a01 / sf, a02 / sf, a12 / sf
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    r = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e1 = q + 2.0 * p * np.cos(phi)
    e3 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    out = np.stack([e1, 3.0 * q - e1 - e3, e3], axis=-1)
    return np.where((p > 1e-30)[..., None], out, q[..., None])


def eigvals3(A: np.ndarray) -> np.ndarray:
    """Eigenvalues, descending (..., 3), of symmetric 3×3 matrices A (..., 3, 3) (:func:`eigvals_sym`)."""
    return eigvals_sym(A[..., 0, 0], A[..., 1, 1], A[..., 2, 2], A[..., 0, 1], A[..., 0, 2], A[..., 1, 2])


def pca(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA over axis -2 of x (..., N, 3): mean (..., 3), eigenvalues descending (..., 3), axes (..., 3, 3) columns."""
    mean, cov = covariance(x)
    lam, vec = np.linalg.eigh(cov)
    return mean, np.clip(lam[..., ::-1], 0.0, None), vec[..., ::-1]


def clusters(canonical: np.ndarray, distance: float) -> np.ndarray:
    """Cluster labels (P,) of the slave's canonical points, average linkage cut at ``distance``."""
    if len(canonical) < 2:
        return np.zeros(len(canonical), dtype=int)
    return fcluster(linkage(canonical, method="average"), t=distance, criterion="distance") - 1


def classify(sigma: np.ndarray, n_demos: int, st: PCESettings) -> dict[str, np.ndarray]:
    """Masks (...,) of the PCA types passed by normalised spreads sigma (..., 3) (descending)."""
    s1, s2, s3 = sigma[..., 0], sigma[..., 1], sigma[..., 2]
    no = np.zeros(s1.shape, dtype=bool)
    out = {
        "p2p": np.linalg.norm(sigma, axis=-1) < st.p2p_spread,
        "p2l": (s1 > st.line_major) & (s2 < st.line_minor),
        "p2P": (s1 > st.plane_major) & (s2 > st.plane_major) & (s3 < st.plane_minor)
               & (s2 > st.plane_ratio * np.maximum(s1, 1e-12)),
    }
    for t, m in (("p2p", st.min_demos_p2p), ("p2l", st.min_demos_p2l), ("p2P", st.min_demos_p2P)):
        if n_demos < m:
            out[t] = no
    return out


def _residual(t: str, sigma: np.ndarray, st: PCESettings) -> np.ndarray:
    if t == "p2p":
        return np.linalg.norm(sigma, axis=-1) / st.p2p_spread
    if t == "p2l":
        return np.linalg.norm(sigma[..., 1:], axis=-1) / st.line_minor
    return sigma[..., 2] / st.plane_minor


def estimate(local_end: np.ndarray, slave_canonical: np.ndarray, s_slave: float, s_master: float,
             st: PCESettings | None = None, fit_curve=None, fit_surface=None,
             labels: np.ndarray | None = None) -> list[Found]:
    """Constraints of a slave in a master's candidate frames from end positions ``local_end`` (F, N, P, 3).

    ``fit_curve`` / ``fit_surface``: the PME fitters (``X (N, 3) -> manifold``); None skips p2c / p2S.
    ``labels``: :func:`clusters` of the slave's canonical points when known (the learner caches them).
    """
    st = st or PCESettings()
    F, N, P, _ = local_end.shape
    mean, cov = moments(np.swapaxes(local_end, 1, 2))                   # (F, P, 3), six (F, P)
    sigma = np.sqrt(np.clip(eigvals_sym(*cov), 0.0, None)) / max(s_slave, 1e-9)
    masks = classify(sigma, N, st)
    dist = np.linalg.norm(mean, axis=-1) / max(s_master, 1e-9)          # (F, P)
    if labels is None:
        labels = clusters(slave_canonical, st.cluster_distance * s_slave)
    found: list[Found] = []
    taken = np.zeros((F, P), dtype=bool)
    for c in np.unique(labels):
        in_c = labels == c
        for t in ("p2p", "p2l", "p2P"):
            ok = masks[t] & in_c[None, :]
            if not ok.any():
                continue
            score = np.where(ok, _residual(t, sigma, st) + st.origin_weight * dist, np.inf)
            f, p = np.unravel_index(int(np.argmin(score)), score.shape)
            found.append(_pca_found(t, int(f), int(p), mean, cov, sigma, float(score[f, p])))
        taken |= (masks["p2p"] | masks["p2l"] | masks["p2P"]) & in_c[None, :]
        found += _manifolds(local_end, sigma, dist, in_c, taken, s_slave, st, fit_curve, fit_surface)
    return found


def _pca_found(t, f, p, mean, cov, sigma, score) -> Found:
    m = mean[f, p]
    c00, c11, c22, c01, c02, c12 = (float(c[f, p]) for c in cov)
    A = np.array([[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]])
    axes = np.linalg.eigh(A)[1][:, ::-1]                              # axes only for the selected candidate
    if t == "p2p":
        geo = {"target": m.tolist()}
    elif t == "p2l":
        geo = {"point": m.tolist(), "direction": axes[:, 0].tolist()}
    else:
        geo = {"point": m.tolist(), "normal": axes[:, 2].tolist()}
    return Found(type=t, keypoint=p, frame=f, geometry=geo, spread=sigma[f, p].tolist(), score=score)


def _manifolds(local_end, sigma, dist, in_c, taken, s_slave, st, fit_curve, fit_surface) -> list[Found]:
    """p2c / p2S for a cluster whose points passed no PCA type: PME on the flattest few candidates."""
    N = local_end.shape[1]
    out: list[Found] = []
    free = in_c[None, :] & ~taken
    specs = []
    if fit_curve is not None and N >= st.min_demos_p2c:
        specs.append(("p2c", fit_curve, free & (sigma[..., 0] > st.line_major)))
    if fit_surface is not None and N >= st.min_demos_p2S:
        specs.append(("p2S", fit_surface, free & (sigma[..., 1] > st.plane_major) & (sigma[..., 2] >= st.plane_minor)))
    for t, fit, cand in specs:
        if not cand.any():
            continue
        flat = sigma[..., 1] if t == "p2c" else sigma[..., 2]
        order = np.argsort(np.where(cand, flat, np.inf), axis=None)[: st.manifold_candidates]
        best = None
        for k in order:
            f, p = np.unravel_index(int(k), cand.shape)
            if not cand[f, p]:
                continue
            try:
                m = fit(local_end[f, :, p])
            except (ValueError, RuntimeError, FloatingPointError, np.linalg.LinAlgError):
                continue
            res = m.rms / max(s_slave, 1e-9)
            limit = st.curve_residual if t == "p2c" else st.manifold_residual
            if not (st.curvature_min <= m.curvature <= st.curvature_max and res < limit):
                continue
            score = res / limit + st.origin_weight * float(dist[f, p])
            if best is None or score < best.score:
                if t == "p2c":
                    geo = {"curve": np.asarray(m.samples).tolist()}
                else:
                    g = np.asarray(m.grid)
                    geo = {"surface": g.reshape(-1, g.shape[-1]).tolist(), "grid": [g.shape[0], g.shape[1]]}
                best = Found(type=t, keypoint=int(p), frame=int(f), geometry=geo,
                             spread=sigma[f, p].tolist(), score=score)
        if best is not None:
            out.append(best)
    return out
