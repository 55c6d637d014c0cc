"""Bad trajectories give a LearnerError naming the demo and the key."""
import numpy as np
import pytest

from bikvil_learner import LearnerError, learn
from bikvil_shared.trajectory import Demo
from learner.test_core_world import make


def _demos(n=3):
    return make("unimanual", n, seed=3)


def test_nan_in_object_points():
    ds = _demos()
    ds[1].points["spoon"][4, 7, 1] = np.nan
    with pytest.raises(LearnerError, match=r"d01.*points/spoon.*NaN"):
        learn(ds)


def test_wrong_shapes():
    ds = _demos()
    ds[2].points["plate"] = ds[2].points["plate"][:, :, :2]
    with pytest.raises(LearnerError, match=r"d02.*points/plate.*shape"):
        learn(ds)
    ds = _demos()
    ds[0].hands["left_hand"] = ds[0].hands["left_hand"][:, :20]
    with pytest.raises(LearnerError, match=r"d00.*hands/left_hand.*shape"):
        learn(ds)


def test_point_counts_differ_between_demos():
    ds = _demos()
    ds[1].points["spoon"] = ds[1].points["spoon"][:, :250]
    ds[1].canonical.pop("spoon")
    with pytest.raises(LearnerError, match=r"d01.*points/spoon: 250 points but demo 'd00' has 300"):
        learn(ds)


def test_unknown_hand_name():
    ds = _demos()
    ds[1].hands["third_hand"] = ds[1].hands["left_hand"]
    with pytest.raises(LearnerError, match=r"d01.*hands/third_hand.*unknown hand"):
        learn(ds)


def test_single_frame_demo_and_no_demos():
    ds = _demos()
    d = ds[0]
    ds[0] = Demo(task=d.task, demo=d.demo, time=d.time[:1], points={k: v[:1] for k, v in d.points.items()},
                 hands={k: v[:1] for k, v in d.hands.items()})
    with pytest.raises(LearnerError, match=r"d00.*time.*T >= 2"):
        learn(ds)
    with pytest.raises(LearnerError, match="at least 1 demo"):
        learn([])


def test_objects_hands_and_tasks_differ_between_demos():
    ds = _demos()
    ds[2].points.pop("plate")
    ds[2].canonical.pop("plate")
    ds[2].categories.pop("plate")
    with pytest.raises(LearnerError, match=r"d02.*points/plate.*present in demo 'd00' only"):
        learn(ds)
    ds = _demos()
    ds[1].hands.pop("left_hand")
    with pytest.raises(LearnerError, match=r"d01.*hands/left_hand"):
        learn(ds)
    ds = _demos()
    ds[1].task = "other"
    with pytest.raises(LearnerError, match=r"d01.*task 'other'"):
        learn(ds)
    ds = _demos()
    ds[1].demo = "d00"
    with pytest.raises(LearnerError, match="used twice"):
        learn(ds)


def test_hand_mostly_undetected_and_reserved_names():
    ds = _demos()
    ds[0].hands["left_hand"][:40] = np.nan
    with pytest.raises(LearnerError, match=r"d00.*hands/left_hand.*missing in 80%"):
        learn(ds)
    ds = _demos()
    ds[0].hands["left_hand"][5:9] = np.nan          # short gaps are filled
    assert learn(ds).n_demos == 3
    ds = _demos()
    for d in ds:
        d.points["virtual_x"] = d.points.pop("plate")
        d.canonical.pop("plate")
        d.categories.pop("plate")
    with pytest.raises(LearnerError, match="reserved"):
        learn(ds)


def test_not_a_demo():
    with pytest.raises(LearnerError, match="demo #0"):
        learn([{"points": {}}])
