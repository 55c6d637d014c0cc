"""Motion saliency: a still object is static, a moving one is not; virtual objects hold the t = 0 cloud."""
import numpy as np

from bikvil_learner.saliency import motion, smooth, virtual_points
from bikvil_learner.settings import SaliencySettings


def _points(N=4, T=30, P=50, move=0.3, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.05, 0.05, (P, 3))
    s = np.linspace(0, 1, T)[:, None, None]
    x = np.stack([base + s * np.array([move, 0, 0]) for _ in range(N)])
    return x + rng.normal(0, 0.0005, x.shape)


def test_still_object_is_static():
    m = motion(_points(move=0.0))
    assert m.static and m.fixed_demos.all() and not m.moving_steps.any()


def test_moving_object_is_not_static():
    m = motion(_points(move=0.3))
    assert not m.static and not m.fixed_demos.any()
    assert (m.speed > 0.005).mean() > 0.8


def test_static_needs_almost_all_demos_fixed():
    x = _points(N=5, move=0.0)
    x[0] = _points(N=1, move=0.3)[0]
    assert motion(x).static                                            # 4 of 5 fixed
    x[1] = _points(N=1, move=0.3, seed=2)[0]
    assert not motion(x).static                                        # 3 of 5


def test_window_is_clamped_for_short_trajectories():
    for T in (2, 3, 4, 8):
        pos, vel = smooth(_points(T=T), SaliencySettings())
        assert pos.shape == vel.shape == (4, T, 50, 3)
        assert np.allclose(vel.mean(axis=(0, 1, 2))[0], 0.3 / (T - 1), rtol=0.05)


def test_virtual_points_hold_first_frame():
    x = _points()
    v = virtual_points(x)
    assert v.shape == x.shape and np.allclose(v[:, -1], x[:, 0])
