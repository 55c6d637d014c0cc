"""VMPs reproduce the mean demo and pass exactly through start, goal and via points."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bikvil_proto import decode, encode
from bikvil_proto.model import VMP
from bikvil_learner import vmp as V


def demos(n=5, T=30, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)[:, None]
    out = []
    for _ in range(n):
        y0, g = rng.normal(0, 0.05, 3), np.array([0.4, 0.1, 0.2]) + rng.normal(0, 0.02, 3)
        bump = np.array([0.0, 0.0, 0.15]) * np.sin(np.pi * t) * (1 + 0.1 * rng.normal())
        out.append(y0 + (g - y0) * t + bump)
    return out


def test_defaults_and_shapes():
    m = V.fit_vmp(demos(), [2.0, 2.2, 1.8, 2.0, 2.0])
    assert len(m.centres) == 20 and m.centres[0] == pytest.approx(1.2) and m.centres[-1] == pytest.approx(-0.2)
    assert m.width == 0.1 and m.weights.to_numpy().shape == (20, 3)
    assert m.duration == pytest.approx(2.0)
    assert V.evaluate(m, 0.5).shape == (3,)
    assert V.evaluate(m, np.linspace(0, 1, 7)).shape == (7, 3)
    assert V.rollout(m, 50).shape == (50, 3)
    assert decode(encode(m), VMP) == m                           # travels on the bus unchanged


def test_reproduces_the_mean_demo():
    ds = demos(6)
    m = V.fit_vmp(ds, [1.0] * 6)
    mean = np.mean(ds, axis=0)
    roll = V.rollout(m, 30)
    assert np.abs(roll - mean).max() < 2e-3                       # within 2 mm of the mean demo
    assert np.allclose(roll[0], mean[0], atol=1e-9) and np.allclose(roll[-1], mean[-1], atol=1e-9)


def test_single_demo_and_different_lengths():
    d = demos(1, T=40)[0]
    m = V.fit_vmp([d], [1.0])
    assert np.abs(V.rollout(m, 40) - d).max() < 2e-3
    ds = [demos(1, T=T, seed=T)[0] for T in (20, 30, 45)]
    m = V.fit_vmp(ds, [1, 1, 1])
    assert np.allclose(V.evaluate(m, 1.0), np.mean([x[0] for x in ds], axis=0))


def test_adapt_passes_exactly_through_start_goal_and_via_points():
    m = V.fit_vmp(demos(), None)
    start, goal = np.array([0.1, -0.1, 0.0]), np.array([0.5, 0.3, 0.1])
    via = [(0.5, [0.3, 0.0, 0.4]), (0.2, np.array([0.45, 0.25, 0.2]))]
    a = V.adapt(m, start=start, goal=goal, via=via)
    assert np.allclose(V.evaluate(a, 1.0), start, atol=1e-12)
    assert np.allclose(V.evaluate(a, 0.0), goal, atol=1e-12)
    for s, y in via:
        assert np.allclose(V.evaluate(a, s), y, atol=1e-12)
    roll = V.rollout(a, 101)
    assert np.allclose(roll[0], start) and np.allclose(roll[-1], goal)
    assert np.abs(np.diff(roll, axis=0)).max() < 0.05             # smooth, no jumps
    # the original is unchanged, and a new via point at the same phase replaces the old one
    assert m.via_points == []
    b = V.adapt(a, via=[(0.5, [0.0, 0.0, 0.0])])
    assert len(b.via_points) == 2 and np.allclose(V.evaluate(b, 0.5), 0.0, atol=1e-12)


def test_adapt_keeps_the_learned_shape():
    m = V.fit_vmp(demos(), None)
    shift = np.array([0.2, 0.2, 0.2])
    a = V.adapt(m, start=np.array(m.start) + shift, goal=np.array(m.goal) + shift)
    assert np.allclose(V.rollout(a, 30), V.rollout(m, 30) + shift, atol=1e-9)


def test_bad_inputs():
    with pytest.raises(ValueError, match="at least one"):
        V.fit_vmp([], [])
    with pytest.raises(ValueError, match="trajectory 1"):
        V.fit_vmp([np.zeros((10, 3)), np.zeros((10, 2))], [1, 1])
    with pytest.raises(ValueError, match="trajectory 0: contains NaN"):
        V.fit_vmp([np.full((10, 3), np.nan)], [1])
    with pytest.raises(ValueError, match="durations"):
        V.fit_vmp([np.zeros((10, 3))], [1, 2])
    m = V.fit_vmp(demos(), None)
    with pytest.raises(ValueError, match="strictly between"):
        V.adapt(m, via=[(1.0, [0, 0, 0])])
    with pytest.raises(ValueError, match="goal: expected 3"):
        V.adapt(m, goal=[0, 0])
    with pytest.raises(ValueError, match="via point 0"):
        V.adapt(m, via=[0.5])


def test_pose_vmp_with_orientation():
    rng = np.random.default_rng(3)
    ref = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    trajs = []
    for _ in range(4):
        ang = np.linspace(60, 90, 30) + rng.normal(0, 1)
        R = Rotation.from_euler("z", ang[:, None], degrees=True).as_matrix()
        p = np.linspace([0, 0, 0], [0.3, 0.1, 0.2], 30)
        trajs.append(V.poses_to_vectors(p, R, ref))
    m = V.fit_vmp(trajs, None)
    assert len(m.goal) == 6
    p, R = V.vectors_to_poses(V.rollout(m, 30), ref)
    assert p.shape == (30, 3) and R.shape == (30, 3, 3)
    ang = Rotation.from_matrix(R).as_euler("xyz", degrees=True)[:, 2]
    assert ang[0] == pytest.approx(60, abs=2) and ang[-1] == pytest.approx(90, abs=2)
    back = V.poses_to_vectors(p, R, ref)
    assert np.allclose(back, V.rollout(m, 30), atol=1e-9)
