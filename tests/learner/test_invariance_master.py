"""Pose invariance criterion: the object whose end pose is invariant relative to a static object is master."""
import numpy as np

from bikvil_learner.invariance import angle, end_variability, mean_rotation, rank
from bikvil_shared.geometry import rotation_about


def _poses(N, rot_spread, pos_spread, seed):
    rng = np.random.default_rng(seed)
    R = np.stack([rotation_about(rng.normal(size=3), rng.normal(0, rot_spread)) for _ in range(N)])
    p = rng.normal(0, pos_spread, (N, 3))
    return R[:, None], p[:, None]                                         # (N, T=1, 3, 3), (N, 1, 3)


def test_mean_rotation_and_angle():
    R = np.stack([rotation_about([0, 0, 1], a) for a in (-0.2, 0.0, 0.2)])
    assert np.allclose(mean_rotation(R), np.eye(3), atol=1e-9)
    assert np.allclose(angle(R), [0.2, 0.0, 0.2])


def test_end_variability_is_zero_for_a_rigidly_attached_object():
    Rs, ps = _poses(6, 1.0, 0.3, 0)
    off_R, off_p = rotation_about([1, 0, 0], 0.4), np.array([0.1, 0, 0])
    Rl = Rs[:, 0] @ off_R
    pl = ps[:, 0] + np.einsum("nij,j->ni", Rs[:, 0], off_p)
    rp, ro = end_variability(Rl, pl, Rs[:, 0], ps[:, 0], 0.1)
    assert rp < 1e-9 and ro < 1e-6


def test_upright_cup_is_master_of_tilting_kettle():
    """Pouring: the cup moves further than the kettle but keeps its orientation (paper §VI, Fig. 1)."""
    N = 6
    ident = (np.broadcast_to(np.eye(3), (N, 1, 3, 3)), np.zeros((N, 1, 3)))
    cup = (np.broadcast_to(np.eye(3), (N, 1, 3, 3)), _poses(N, 0, 0.3, 1)[1])       # moves a lot, never turns
    kettle = _poses(N, 0.6, 0.1, 2)                                                  # moves less, tilts
    poses = {"cup": cup, "kettle": kettle, "virtual_cup": ident, "virtual_kettle": ident}
    inv = rank(poses, ["kettle", "cup"], ["virtual_cup", "virtual_kettle"], {"cup": 0.1, "kettle": 0.2})
    assert inv.order == ["cup", "kettle"]
    assert inv.ratios[("virtual_cup", "cup")][1] < 1e-6


def test_order_is_total_and_deterministic_with_one_demo():
    ident = (np.broadcast_to(np.eye(3), (1, 1, 3, 3)), np.zeros((1, 1, 3)))
    inv = rank({"b": ident, "a": ident, "v": ident}, ["b", "a"], ["v"], {"a": 0.1, "b": 0.1})
    assert inv.order == ["a", "b"]
