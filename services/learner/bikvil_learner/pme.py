"""Principal manifold estimation (PME, after Meng & Eloyan 2021) for curves (d = 1) and surfaces (d = 2).

The method, implemented from the paper's description:

1. **Data reduction.** With many points, k-means centres μ_j with weights θ_j (share of points) stand for the
   data; with few points (the learner's case: one point per demo, 2-20 points) every point is its own centre.
2. **Initial parameters.** ISOMAP: geodesic distances on a k-nearest-neighbour graph, classical MDS to d
   dimensions, giving t_j ∈ R^d per centre.
3. **Smoothing step.** A thin-plate spline f: R^d → R^D minimising
   Σ_j θ_j ‖μ_j − f(t_j)‖² + λ·J(f) (J the thin-plate bending energy), solved in closed form:
   f(t) = Σ_j s_j η(‖t − t_j‖) + a_0 + A t with η(r) = r³ (d = 1) or r² log r (d = 2), and
   [[E + λ W⁻¹, P], [Pᵀ, 0]] [s; a] = [μ; 0]. λ is picked by generalised cross-validation of this
   linear smoother at the initial parameters (keeping at least two residual degrees of freedom, so a
   few noisy points are smoothed rather than interpolated; see ``PMESettings``).
4. **Projection step.** t_j ← argmin_t ‖μ_j − f(t)‖ (dense evaluation, then Gauss-Newton refinement).
5. Repeat 3-4 until the weighted mean squared distance changes by less than ``tol`` (relative).

The fitted curve is re-parametrised by arc length to [0, 1]; a surface's parameters are scaled to [0, 1]² over
the data's parameter box.

**Curvature score** (what the learner compares to [0.3, 2.0], docs/learner.md): the curve's *total turning*
∫|κ| ds in units of π rad, i.e. half turns. A straight line scores 0, a quarter circle 0.5, a semicircle 1, a full
circle 2, independent of scale. Below 0.3 (≈ 54°) the curve is nearly straight: a line (p2l) would describe the
points about as well. Above 2.0 the curve turns more than once around, which N ≤ 20 demo points cannot support:
the fit follows noise. For a surface the score is the largest total turning along straight parameter lines across
the data (8 directions × 5 offsets around the parameters' centroid, each clipped to the data's footprint), so a
cylinder patch scores like its cross-section curve and a plane scores 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import shortest_path


@dataclass
class PMESettings:
    """Settings of principal manifold estimation (defaults suit 2-50 points)."""

    max_centres: int = 60            #: more points than this are reduced to this many k-means centres
    n_neighbours: int = 5            #: k of the ISOMAP neighbour graph (raised until the graph is connected)
    lambdas: tuple[float, ...] = tuple(float(x) for x in np.logspace(-8, 1, 10))
    """candidate smoothing weights λ (relative to the data's scale: the parameters are scaled to unit range)"""
    min_residual_dof: float = 2.0
    """a curve's λ keeps at least this many residual degrees of freedom n − tr H: with 8-20 noisy points plain GCV
    often nearly interpolates them, an S-shaped curve (a wavy surface) through the noise that scores as bent"""
    min_residual_dof_surface: float = 3.0
    """the same for surfaces"""
    gcv_gamma: float = 1.0
    """γ of the (modified) GCV n·RSS / (n − γ·tr H)² that picks λ (1 = plain GCV)"""
    max_iter: int = 10               #: most alternations of smoothing and projection
    tol: float = 1e-3
    """stop when the mean squared distance (unit-scaled data) changes by less than tol·max(msd, 0.01)"""
    curve_samples: int = 101         #: polyline samples M of a fitted curve
    surface_grid: int = 21           #: grid nu = nv of a fitted surface
    surface_directions: int = 8      #: parameter-line directions tried for a surface's curvature score
    project_grid: int = 60           #: coarse evaluations per parameter axis before Gauss-Newton (curves)
    project_grid_2d: int = 20        #: the same for surfaces (per axis)
    extend: float = 0.0              #: extend the parameter range by this fraction on each side


# -- thin-plate spline ------------------------------------------------------------------------------------------

def _eta(r: np.ndarray, d: int) -> np.ndarray:
    if d == 1:
        return r ** 3
    with np.errstate(divide="ignore", invalid="ignore"):
        out = r * r * np.log(r)
    return np.where(r > 0, out, 0.0)


def _poly(t: np.ndarray) -> np.ndarray:
    return np.hstack([np.ones((t.shape[0], 1)), t])


def _dist(t: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Euclidean distances (n, m) between parameters t (n, d) and knots (m, d); |t − t_j| directly for d = 1."""
    if knots.shape[1] == 1:
        return np.abs(t[:, :1] - knots[:, 0][None, :])
    diff = t[:, None, :] - knots[None, :, :]
    return np.sqrt(np.einsum("nmi,nmi->nm", diff, diff))


@dataclass
class _TPS:
    """A fitted thin-plate spline f(t) = Σ s_j η(‖t − t_j‖) + P(t) a."""

    knots: np.ndarray   # (n, d)
    s: np.ndarray       # (n, D)
    a: np.ndarray       # (d + 1, D)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_2d(t)
        return _eta(_dist(t, self.knots), self.knots.shape[1]) @ self.s + self.a[0] + t @ self.a[1:]

    def jacobian(self, t: np.ndarray) -> np.ndarray:
        """df/dt (n, D, d): ∂η/∂t = 3 r (t − t_j) for d = 1, (2 log r + 1)(t − t_j) for d = 2."""
        t = np.atleast_2d(t)
        d = self.knots.shape[1]
        diff = t[:, None, :] - self.knots[None, :, :]            # (n, m, d)
        r = _dist(t, self.knots)
        if d == 1:
            g = 3.0 * r
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                g = np.where(r > 0, 2.0 * np.log(r) + 1.0, 0.0)
        # Σ_m g_nm (t_n − t_m)_i s_mk per parameter axis i: d small matrix products instead of one einsum
        return np.stack([(g * diff[:, :, i]) @ self.s for i in range(d)], axis=2) + self.a[1:].T[None]


def _tps_system(t: np.ndarray, w: np.ndarray, lam: float, E: np.ndarray | None = None) -> np.ndarray:
    """The spline's linear system at parameters t; ``E`` = η(‖t_i − t_j‖) when already known."""
    n, d = t.shape
    if E is None:
        E = _eta(np.linalg.norm(t[:, None, :] - t[None, :, :], axis=2), d)
    P = _poly(t)
    A = np.zeros((n + d + 1, n + d + 1))
    A[:n, :n] = E + lam * np.diag(1.0 / w)
    A[:n, n:] = P
    A[n:, :n] = P.T
    return A


def _tps_fit(t: np.ndarray, Y: np.ndarray, w: np.ndarray, lam: float) -> _TPS:
    n, d = t.shape
    A = _tps_system(t, w, lam)
    rhs = np.vstack([Y, np.zeros((d + 1, Y.shape[1]))])
    sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
    return _TPS(t.copy(), sol[:n], sol[n:])


def _gcv_lambda(t: np.ndarray, Y: np.ndarray, w: np.ndarray, lambdas, gamma: float = 1.0,
                min_dof: float = 0.5) -> float:
    """λ minimising GCV(λ) = n·RSS_w / (n − γ·tr H)², H the smoother matrix of the spline at parameters t
    (γ > 1: the modified GCV that keeps few points from being interpolated)."""
    n, d = t.shape
    if n <= d + 2:
        return float(min(lambdas))
    r = np.linalg.norm(t[:, None, :] - t[None, :, :], axis=2)
    E = _eta(r, d)
    EP = np.hstack([E, _poly(t)])
    best, best_score = float(min(lambdas)), np.inf
    for lam in lambdas:
        A = _tps_system(t, w, lam, E)
        try:
            inv = np.linalg.pinv(A)[:, :n]
        except np.linalg.LinAlgError:
            continue
        H = EP @ inv                                 # fitted values = H Y
        res = Y - H @ Y
        rss = float(np.sum(w[:, None] * res ** 2))
        tr = float(np.trace(H))
        dof = n - gamma * tr
        if dof <= 0.5 or n - tr < min_dof:
            continue
        score = n * rss / dof ** 2
        if score < best_score * (1 - 1e-9):
            best, best_score = float(lam), score
    return best


# -- initial parameters -----------------------------------------------------------------------------------------

def _reduce(X: np.ndarray, k: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """k-means centres and weights (share of points) when there are more than k points."""
    n = X.shape[0]
    if n <= k:
        return X.copy(), np.full(n, 1.0 / n)
    from scipy.cluster.vq import kmeans2
    C, lab = kmeans2(X, k, minit="++", seed=seed)
    cnt = np.bincount(lab, minlength=k).astype(float)
    keep = cnt > 0
    return C[keep], cnt[keep] / n


def _isomap(X: np.ndarray, d: int, k: int) -> np.ndarray:
    """ISOMAP embedding (n, d): geodesics on a kNN graph (k raised until connected) then classical MDS."""
    n = X.shape[0]
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    order = np.argsort(D, axis=1)
    G = None
    for kk in range(min(k, n - 1), n):
        W = np.zeros_like(D)
        rows = np.repeat(np.arange(n), kk)
        cols = order[:, 1:kk + 1].ravel()
        W[rows, cols] = D[rows, cols]
        W = np.maximum(W, W.T)
        G = shortest_path(W, directed=False)
        if np.isfinite(G).all():
            break
    J = np.eye(n) - 1.0 / n
    B = -0.5 * J @ (G ** 2) @ J
    vals, vecs = np.linalg.eigh(B)
    idx = np.argsort(vals)[::-1][:d]
    return vecs[:, idx] * np.sqrt(np.maximum(vals[idx], 1e-12))


# -- projection -------------------------------------------------------------------------------------------------

def _project(f: _TPS, X: np.ndarray, lo: np.ndarray, hi: np.ndarray, n_grid: int) -> np.ndarray:
    """Parameters t (n, d) in the box [lo, hi] of the closest points f(t) to each row of X."""
    d = lo.shape[0]
    axes = [np.linspace(lo[i], hi[i], n_grid) for i in range(d)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    F = f(grid)
    d2 = ((X[:, None, :] - F[None, :, :]) ** 2).sum(axis=2)
    t = grid[np.argmin(d2, axis=1)].copy()
    step = (hi - lo) / (n_grid - 1)
    f0 = f(t)
    for _ in range(4):   # Gauss-Newton on ‖x − f(t)‖², steps kept in the box
        Jc = f.jacobian(t)                                       # (n, D, d)
        r = X - f0
        JT = np.swapaxes(Jc, 1, 2)                               # (n, d, D)
        JtJ = JT @ Jc + 1e-12 * np.eye(d)
        Jtr = JT @ r[..., None]                                  # (n, d, 1)
        dt = (Jtr[:, :, 0] / JtJ[:, :, 0]) if d == 1 else np.linalg.solve(JtJ, Jtr)[..., 0]
        dt = np.clip(dt, -step, step)
        t_new = np.clip(t + dt, lo, hi)
        f_new = f(t_new)
        better = ((X - f_new) ** 2).sum(1) <= (r ** 2).sum(1)
        t[better] = t_new[better]
        f0[better] = f_new[better]
    return t


# -- the fit ----------------------------------------------------------------------------------------------------

def _normalise(t: np.ndarray) -> np.ndarray:
    """Shift parameters to start at 0 and scale them by one factor so the widest axis spans [0, 1]
    (one factor for all axes keeps the bending energy isotropic)."""
    lo = t.min(axis=0)
    span = float((t.max(axis=0) - lo).max())
    return (t - lo) / (span if span > 1e-12 else 1.0)


def _alternate(Y: np.ndarray, w: np.ndarray, t: np.ndarray, lam: float, st: PMESettings):
    """Alternate smoothing and projection from parameters t. Returns (f, box lo, box hi, t, objective, msd)."""
    d = t.shape[1]
    t = _normalise(t)
    n_grid = st.project_grid if d == 1 else st.project_grid_2d
    prev = np.inf
    for _ in range(st.max_iter):
        f = _tps_fit(t, Y, w, lam)
        lo, hi = t.min(axis=0), t.max(axis=0)
        ext = st.extend * (hi - lo)
        lo, hi = lo - ext, hi + ext
        t = _project(f, Y, lo, hi, n_grid)
        msd = float(np.sum(w * ((Y - f(t)) ** 2).sum(1)))
        if np.isfinite(prev) and abs(prev - msd) <= st.tol * max(prev, 1e-2):
            break
        prev = msd
        t = _normalise(t)   # keep the parameters spread over the box, so the box always covers the data
    r = np.linalg.norm(f.knots[:, None] - f.knots[None], axis=2)
    bending = float(np.trace(f.s.T @ _eta(r, d) @ f.s))
    return f, lo, hi, t, msd + lam * abs(bending), msd


def _fit(X: np.ndarray, d: int, st: PMESettings) -> tuple[_TPS, np.ndarray, np.ndarray, np.ndarray, float]:
    """PME of dimension d. Returns (f, parameter box lo, hi, params of the centres, mean squared distance).

    The initial parameters come from ISOMAP, which λ is chosen on. For surfaces the first two principal components
    are tried as well, and the fit with the lower PME objective Σθ‖μ − f(t)‖² + λJ(f) is kept (PCA wins on gently
    bent patches, where ISOMAP's graph geodesics zig-zag; ISOMAP on strongly bent ones).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] < d + 2:
        raise ValueError(f"PME of dimension {d} needs an (N, D) array with N >= {d + 2} points, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("PME input contains NaN or infinite values")
    mu, w = _reduce(X, st.max_centres)
    centre = mu.mean(0)
    scale = float(np.sqrt(((mu - centre) ** 2).sum(1).mean()))
    if scale <= 1e-12:
        raise ValueError("PME input points all coincide: no manifold to fit")
    Y = (mu - centre) / scale                    # fit in unit scale, so λ is scale-free
    _, sv, Vt = np.linalg.svd(Y, full_matrices=False)
    if d == 2 and (sv.shape[0] < 2 or sv[1] < 1e-6 * sv[0]):
        raise ValueError("PME surface input points lie on one line: no surface to fit")
    t_iso = _normalise(_isomap(Y, d, st.n_neighbours))
    lam = _gcv_lambda(t_iso, Y, w, st.lambdas, st.gcv_gamma,
                      st.min_residual_dof if d == 1 else st.min_residual_dof_surface)
    fits = [_alternate(Y, w, t_iso, lam, st)]
    if d == 2:
        fits.append(_alternate(Y, w, Y @ Vt[:d].T, lam, st))
    f, lo, hi, t, _, msd = min(fits, key=lambda r: r[4])
    f = _TPS(f.knots, f.s * scale, f.a * scale)   # back to data units
    f.a[0] += centre
    return f, lo, hi, t, msd * scale ** 2


def _surface_turning(f: _TPS, t: np.ndarray, n_dir: int, n_samples: int = 41) -> float:
    """Largest total turning (radians) of the surface along straight parameter lines near the centroid of the data's
    parameters t (n, 2): ``n_dir`` directions × 5 offsets (0, ±½, ±1 standard deviation), clipped to the hull of t."""
    from scipy.spatial import ConvexHull, QhullError

    c = t.mean(axis=0)
    half = float(np.linalg.norm(t.max(0) - t.min(0)))
    a = np.linspace(-half, half, n_samples)
    sd = float(t.std(axis=0).mean())
    th = np.linspace(0.0, np.pi, n_dir, endpoint=False)
    e = np.stack([np.cos(th), np.sin(th)], 1)                        # (n_dir, 2) directions
    nrm = np.stack([-np.sin(th), np.cos(th)], 1)
    offs = np.array([-sd, -0.5 * sd, 0.0, 0.5 * sd, sd])
    lines = (c + offs[None, :, None, None] * nrm[:, None, None, :]
             + a[None, None, :, None] * e[:, None, None, :]).reshape(-1, n_samples, 2)   # (L, S, 2)
    try:
        eq = ConvexHull(t).equations                                   # facets: n·x + b <= 0 inside
        inside = ((lines @ eq[:, :2].T + eq[:, 2]) <= 1e-9).all(axis=2)
    except (QhullError, ValueError):
        inside = np.ones(lines.shape[:2], bool)
    keep = inside.sum(1) >= 3
    if not keep.any():
        return 0.0
    lines, inside = lines[keep], inside[keep]
    P = f(lines.reshape(-1, 2)).reshape(lines.shape[0], n_samples, -1)
    best = 0.0
    for k in range(P.shape[0]):
        idx = np.flatnonzero(inside[k])
        best = max(best, _turning(P[k, idx[0]:idx[-1] + 1]))
    return best


def _turning(P: np.ndarray) -> float:
    """Total turning angle (radians) of a polyline (M, D)."""
    seg = np.diff(P, axis=0)
    n = np.linalg.norm(seg, axis=1)
    seg = seg[n > 1e-12] / n[n > 1e-12, None]
    if seg.shape[0] < 2:
        return 0.0
    c = np.clip((seg[:-1] * seg[1:]).sum(1), -1.0, 1.0)
    return float(np.arccos(c).sum())


@dataclass
class PrincipalCurve:
    """A principal curve: ``samples`` (M, D) ordered polyline, uniform in arc length from param 0 to 1.

    ``curvature``: total turning in half turns (see the module docstring); ``length`` metres of the curve;
    ``rms``: root mean squared distance of the fitted points to the curve; ``lam``: the smoothing weight used.
    """

    samples: np.ndarray
    curvature: float
    length: float
    rms: float
    _cum: np.ndarray = field(repr=False, default=None)

    def project(self, x) -> tuple[float, np.ndarray]:
        """(param in [0, 1], closest curve point) of point x (D,)."""
        x = np.asarray(x, dtype=float)
        P = self.samples
        a, b = P[:-1], P[1:]
        ab = b - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-30)
        u = np.clip(((x - a) * ab).sum(1) / L2, 0.0, 1.0)
        q = a + u[:, None] * ab
        i = int(np.argmin(((q - x) ** 2).sum(1)))
        s = self._cum[i] + u[i] * (self._cum[i + 1] - self._cum[i])
        return float(s), q[i]

    def point(self, param: float) -> np.ndarray:
        """The curve point at arc-length parameter ``param`` ∈ [0, 1]."""
        return np.array([np.interp(param, self._cum, self.samples[:, k]) for k in range(self.samples.shape[1])])


def fit_curve(X, settings: PMESettings | None = None) -> PrincipalCurve:
    """Fit a principal curve to points X (N, D), N >= 3. ValueError on too few or non-finite points."""
    st = settings or PMESettings()
    X = np.asarray(X, dtype=float)
    f, lo, hi, t, msd = _fit(X, 1, st)
    tt = np.linspace(lo[0], hi[0], 4 * st.curve_samples)[:, None]
    dense = f(tt)
    seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(cum[-1])
    if length <= 1e-15:
        samples = np.repeat(dense[:1], st.curve_samples, axis=0)
    else:
        u = np.linspace(0.0, length, st.curve_samples)
        samples = np.stack([np.interp(u, cum, dense[:, k]) for k in range(dense.shape[1])], axis=1)
    m = samples.shape[0]
    c = PrincipalCurve(samples=samples, curvature=_turning(samples) / np.pi, length=length, rms=float(np.sqrt(msd)))
    c._cum = np.linspace(0.0, 1.0, m)
    return c


@dataclass
class PrincipalSurface:
    """A principal surface: ``grid`` (nu, nv, 3) of points over parameters (u, v) ∈ [0, 1]².

    ``curvature``: the largest total turning (half turns) along a parameter line across the data (module docstring);
    ``rms``: root mean squared distance of the fitted points to the surface.
    """

    grid: np.ndarray
    curvature: float
    rms: float
    _f: _TPS = field(repr=False, default=None)
    _lo: np.ndarray = field(repr=False, default=None)
    _hi: np.ndarray = field(repr=False, default=None)

    def point(self, u: float, v: float) -> np.ndarray:
        """The surface point at parameters (u, v) ∈ [0, 1]²."""
        return self._f((self._lo + np.array([u, v]) * (self._hi - self._lo))[None])[0]

    def project(self, x) -> tuple[tuple[float, float], np.ndarray]:
        """((u, v) in [0, 1]², closest surface point) of point x (3,)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        t = _project(self._f, x, self._lo, self._hi, 20)[0]
        uv = (t - self._lo) / np.where(self._hi > self._lo, self._hi - self._lo, 1.0)
        return (float(uv[0]), float(uv[1])), self._f(t[None])[0]


def fit_surface(X, settings: PMESettings | None = None) -> PrincipalSurface:
    """Fit a principal surface to points X (N, 3), N >= 4, not all on one line."""
    st = settings or PMESettings()
    X = np.asarray(X, dtype=float)
    f, lo, hi, t, msd = _fit(X, 2, st)
    n = st.surface_grid
    u = np.linspace(lo[0], hi[0], n)
    v = np.linspace(lo[1], hi[1], n)
    uv = np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1).reshape(-1, 2)
    G = f(uv).reshape(n, n, -1)
    return PrincipalSurface(grid=G, curvature=_surface_turning(f, t, st.surface_directions) / np.pi,
                            rms=float(np.sqrt(msd)), _f=f,
                            _lo=lo, _hi=hi)
