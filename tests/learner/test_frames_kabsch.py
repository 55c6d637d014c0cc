"""Candidate local frames: Kabsch recovers a known rotation; demos are expressed in each frame."""
import numpy as np

from bikvil_learner.frames import candidate_frames, farthest_points, frame_poses, to_local
from bikvil_learner.settings import FrameSettings
from bikvil_shared.geometry import kabsch, rotation_about


def _cloud(n=200, seed=0):
    return np.random.default_rng(seed).uniform(-0.1, 0.1, (n, 3)) * [1.0, 0.6, 0.3]


def test_kabsch_recovers_known_rotation_and_translation():
    x = _cloud()
    R = rotation_about([0.3, -0.5, 0.8], 1.1)
    t = np.array([0.2, -0.4, 1.0])
    R_est, t_est = kabsch(x, x @ R.T + t)
    assert np.allclose(R_est, R, atol=1e-9) and np.allclose(t_est, t, atol=1e-9)


def test_frames_follow_the_master_rigidly():
    C = _cloud()
    cf = candidate_frames("plate", C, FrameSettings(candidates=10, neighbours=40, origin_neighbours=10))
    assert len(cf) == 10 and cf.neighbours.shape == (10, 40) and cf.local_coords.shape == (10, 40, 3)
    R = rotation_about([0, 0, 1], 0.7)
    t = np.array([0.5, 0.1, 0.0])
    obs = np.stack([C, C @ R.T + t])                                   # two demos (2, P, 3)
    Rf, of = frame_poses(cf, obs)                                      # (2, F, 3, 3), (2, F, 3)
    assert np.allclose(Rf[1], R @ Rf[0], atol=1e-9)
    # a point rigidly attached to the master has the same local coordinates in both demos
    p = np.array([[0.3, 0.2, 0.1]])
    local = to_local(Rf, of, np.stack([p, p @ R.T + t]))               # (2, F, 1, 3)
    assert np.allclose(local[0], local[1], atol=1e-9)


def test_frame_origin_is_median_of_nearest_canonical_points():
    C = _cloud()
    st = FrameSettings(candidates=5, neighbours=30, origin_neighbours=7)
    cf = candidate_frames("m", C, st)
    for f in range(len(cf)):
        nb = cf.neighbours[f]
        origin = C[nb[0]] - cf.local_coords[f, 0]
        assert np.allclose(origin, np.median(C[nb[:7]], axis=0))
        assert nb[0] == cf.centres[f]


def test_farthest_points_spread_and_small_clouds():
    C = _cloud()
    idx = farthest_points(C, 12)
    assert len(set(idx)) == 12
    assert len(farthest_points(C[:5], 12)) == 5
    cf = candidate_frames("tiny", C[:6], FrameSettings(candidates=4, neighbours=80, origin_neighbours=25))
    assert cf.neighbours.shape == (4, 6)
