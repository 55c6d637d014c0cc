"""Grasp detection: a hand carried with an object grasps it; a hand beside a still or passing object does not."""
import numpy as np

from bikvil_learner.grasp import detect
from bikvil_learner.saliency import motion
from bikvil_learner.settings import GraspSettings

HAND = np.array([[0.0, 0, 0]] + [[0.04 + 0.025 * k, (f - 2) * 0.02, 0] for f in range(5) for k in range(1, 5)])


def _obj(N=4, T=30, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.05, 0.05, (100, 3))
    s = np.linspace(0, 1, T)[:, None, None]
    return np.stack([base + s * np.array([0.4, 0.1 * n, 0.05]) for n in range(N)])


def test_hand_moving_with_object_grasps_it():
    obj = _obj()
    hand = obj[:, :, :1] - obj[:, :1, :1] + HAND + np.array([-0.06, 0, 0.04])   # rigid with the object
    g = detect({"left_hand": hand}, {"cup": obj}, {"cup": motion(obj)}, 0.005)
    assert [(x.hand, x.obj) for x in g] == [("left_hand", "cup")] and g[0].fraction > 0.9


def test_hand_far_away_or_sliding_does_not_grasp():
    obj = _obj()
    far = np.broadcast_to(HAND + np.array([1.0, 1.0, 0]), obj.shape[:2] + (21, 3))
    assert detect({"right_hand": far}, {"cup": obj}, {"cup": motion(obj)}, 0.005) == []
    # close to the object's path but still: contact at times, distances change fast -> no firm grasp
    still = np.broadcast_to(HAND + np.array([0.15, 0.0, 0.05]), obj.shape[:2] + (21, 3))
    assert detect({"right_hand": still}, {"cup": obj}, {"cup": motion(obj)}, 0.005) == []


def test_static_objects_are_not_grasped():
    obj = np.broadcast_to(_obj()[:, :1], (4, 30, 100, 3)).copy()
    hand = np.broadcast_to(HAND + np.array([-0.06, 0, 0.04]), (4, 30, 21, 3))
    assert detect({"left_hand": hand}, {"plate": obj}, {"plate": motion(obj)}, 0.005) == []


def test_firm_grasp_threshold_is_a_setting():
    obj = _obj()
    rng = np.random.default_rng(1)
    hand = obj[:, :, :1] - obj[:, :1, :1] + HAND + np.array([-0.06, 0, 0.04]) + rng.normal(0, 0.004, (4, 30, 21, 3))
    strict = GraspSettings(change_rate=0.0005)
    assert detect({"left_hand": hand}, {"cup": obj}, {"cup": motion(obj)}, 0.005, strict) == []
    assert detect({"left_hand": hand}, {"cup": obj}, {"cup": motion(obj)}, 0.005, GraspSettings(change_rate=0.02))
