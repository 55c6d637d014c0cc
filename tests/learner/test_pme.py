"""Principal manifold estimation recovers known curves and surfaces; its curvature score means what it says."""
import numpy as np
import pytest
from scipy.spatial import Delaunay

from bikvil_learner import pme


def arc(n, radius=0.1, span=np.pi, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(0, span, n))
    X = np.c_[radius * np.cos(th), radius * np.sin(th), np.zeros(n)]
    return X + rng.normal(0, noise, X.shape)


@pytest.mark.parametrize("n", [8, 12, 20])
def test_curve_recovers_noisy_arc(n):
    X = arc(n, noise=0.002, seed=n)
    c = pme.fit_curve(X)
    r = np.linalg.norm(c.samples[:, :2], axis=1)
    assert np.abs(r - 0.1).max() < 0.008                 # the curve lies on the circle (within noise)
    assert np.abs(c.samples[:, 2]).max() < 0.005
    assert c.rms < 0.005
    # semicircle-ish: total turning about one half turn, inside the learner's accepted band [0.3, 2.0]
    assert 0.5 < c.curvature < 1.3
    for x in X:                                          # every point projects close to the curve
        s, p = c.project(x)
        assert 0.0 <= s <= 1.0 and np.linalg.norm(p - x) < 0.01


def test_curve_samples_are_ordered_and_parameters_monotone():
    X = arc(15, seed=3)
    c = pme.fit_curve(X)
    th = np.arctan2(X[:, 1], X[:, 0])
    params = np.array([c.project(x)[0] for x in X])
    order = np.argsort(th)
    d = np.diff(params[order])
    assert np.all(d > 0) or np.all(d < 0)               # parameter follows the arc in one direction
    seg = np.linalg.norm(np.diff(c.samples, axis=0), axis=1)
    assert seg.max() < 3 * seg.mean()                   # uniform in arc length, no jumps
    assert c.length == pytest.approx(0.1 * (th.max() - th.min()), rel=0.1)
    assert np.allclose(c.point(params[0]), c.project(X[0])[1], atol=1e-3)


def test_curve_on_helix_and_line_scores():
    rng = np.random.default_rng(1)
    th = np.linspace(0, 2 * np.pi, 20)
    X = np.c_[np.cos(th), np.sin(th), 0.3 * th] + rng.normal(0, 0.01, (20, 3))
    c = pme.fit_curve(X)
    # helix: total turning = κ·L = L / (1 + 0.3²) over one turn → ≈ 1.92 half turns
    assert c.curvature == pytest.approx(2 * np.pi / np.sqrt(1.09) / np.pi, abs=0.15)
    assert c.length == pytest.approx(2 * np.pi * np.sqrt(1.09), rel=0.05)
    line = np.c_[np.linspace(0, 1, 10), np.zeros(10), np.zeros(10)] + rng.normal(0, 0.001, (10, 3))
    assert pme.fit_curve(line).curvature < 0.3          # a line is rejected as a curve (p2l describes it)
    quarter = arc(10, span=np.pi / 2, seed=4)
    assert pme.fit_curve(quarter).curvature == pytest.approx(0.5 * (np.ptp(np.arctan2(quarter[:, 1], quarter[:, 0])) / (np.pi / 2)), abs=0.1)


def test_curve_is_scale_free_and_handles_many_points():
    X = arc(12, seed=5)
    c1, c2 = pme.fit_curve(X), pme.fit_curve(X * 100)
    assert c1.curvature == pytest.approx(c2.curvature, abs=0.02)
    big = arc(300, noise=0.001, seed=6)                 # reduced to k-means centres
    c = pme.fit_curve(big)
    assert np.abs(np.linalg.norm(c.samples[:, :2], axis=1) - 0.1).max() < 0.01


def paraboloid(n, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, (n, 2))
    return uv, (np.c_[uv, 0.3 * (uv ** 2).sum(1)] * 0.1 + rng.normal(0, noise, (n, 3)))


@pytest.mark.parametrize("n", [10, 16, 30])   # the learner fits p2S from 10 demos on
def test_surface_recovers_paraboloid(n):
    uv, X = paraboloid(n, seed=n)
    s = pme.fit_surface(X)
    assert s.grid.shape == (21, 21, 3)
    rng = np.random.default_rng(99)
    g = rng.uniform(-1, 1, (300, 2))
    g = g[Delaunay(uv).find_simplex(g) >= 0]            # inside the data's footprint
    T = np.c_[g, 0.3 * (g ** 2).sum(1)] * 0.1
    err = np.array([np.linalg.norm(p - s.project(p)[1]) for p in T])
    # 10 scattered points: the fit keeps 3 residual degrees of freedom (so noise does not make it wavy), which
    # flattens a clean 3 cm-deep patch by millimetres; more points, less
    tol = 0.008 if n < 12 else 0.003
    assert np.median(err) < tol and err.max() < 2 * tol  # a 20 cm patch recovered to millimetres
    (u, v), _ = s.project(X[0])
    assert 0 <= u <= 1 and 0 <= v <= 1
    assert np.allclose(s.point(u, v), s.project(X[0])[1], atol=1e-9)
    assert 0.15 < s.curvature < 0.6


def test_surface_with_noise_and_flat_plane():
    _, X = paraboloid(25, noise=0.001, seed=7)
    s = pme.fit_surface(X)
    assert s.rms < 0.003
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-0.1, 0.1, (15, 2)), np.zeros(15)]
    assert pme.fit_surface(P).curvature < 0.05          # a plane bends nowhere
    # a cylinder patch bending one way scores like its cross-section (≈ a quarter circle, 0.47 here); the spline
    # flattens a little at the footprint's edges, so the score is a slight underestimate
    th = rng.uniform(0, np.pi / 2, 30)
    C = np.c_[0.1 * np.cos(th), 0.1 * np.sin(th), rng.uniform(-0.1, 0.1, 30)]
    assert 0.3 < pme.fit_surface(C).curvature <= np.ptp(th) / np.pi + 0.05


def test_bad_inputs_are_clear_errors():
    with pytest.raises(ValueError, match="N >= 3"):
        pme.fit_curve(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        pme.fit_curve(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match="coincide"):
        pme.fit_curve(np.ones((6, 3)))
    with pytest.raises(ValueError, match="one line"):
        pme.fit_surface(np.c_[np.linspace(0, 1, 8), np.zeros(8), np.zeros(8)])
    with pytest.raises(ValueError, match="N >= 4"):
        pme.fit_surface(np.eye(3))


@pytest.mark.parametrize("seed", range(6))
def test_few_noisy_points_on_a_line_are_not_a_bent_curve(seed):
    # 8 demo points along a 20 cm line with 1 cm noise: the curve must smooth the noise, not wind through it
    # (else the learner would accept a p2c where a p2l holds)
    rng = np.random.default_rng(seed)
    X = np.c_[np.linspace(0, 0.2, 8), np.zeros(8), np.zeros(8)] + rng.normal(0, 0.01, (8, 3))
    assert pme.fit_curve(X).curvature < 0.3


@pytest.mark.parametrize("n", [10, 12])
def test_few_noisy_points_on_a_plane_are_not_a_bent_surface(n):
    # 10-12 demo points on a 20 cm plane with 5 mm noise: no wavy surface scored as bent (a p2S where p2P holds)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        X = np.c_[rng.uniform(-0.1, 0.1, (n, 2)), rng.normal(0, 0.005, n)]
        assert pme.fit_surface(X).curvature < 0.3
