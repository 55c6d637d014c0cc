"""The learner's per-demo cache: demos added one by one give the model learned from scratch; a changed setting or
a replaced trajectory is not served from the cache."""
import dataclasses

import numpy as np

from bikvil_learner import LearnCache, Settings, learn, model_to_json
from bikvil_learner.service import LearnerCore
from bikvil_learner.store import DemoStore
from learner.test_core_world import make


def _plain(m) -> dict:
    d = model_to_json(m)
    d.pop("header", None)
    return d


def _assert_same(a, b) -> None:
    """Same graph, constraints, grasps, coordination and VMP weights (1e-9), then the whole model equal."""
    assert [(o.name, o.kind, o.level, o.static) for o in a.objects] == [(o.name, o.kind, o.level, o.static)
                                                                        for o in b.objects]
    assert [(e.master, e.slave, e.kind) for e in a.edges] == [(e.master, e.slave, e.kind) for e in b.edges]
    assert a.coordination == b.coordination
    for ea, eb in zip(a.edges, b.edges):
        assert [(c.type, c.keypoint, c.frame) for c in ea.constraints] == [(c.type, c.keypoint, c.frame)
                                                                           for c in eb.constraints]
        for ca, cb in zip(ea.constraints, eb.constraints):
            np.testing.assert_allclose(ca.vmp.weights.to_numpy(), cb.vmp.weights.to_numpy(), rtol=0, atol=1e-9)
            np.testing.assert_allclose(ca.spread, cb.spread, rtol=0, atol=1e-9)
        if ea.grasp is not None or eb.grasp is not None:
            assert ea.grasp.frame == eb.grasp.frame and ea.grasp.symmetric_with == eb.grasp.symmetric_with
            np.testing.assert_allclose(ea.grasp.hand_points.to_numpy(), eb.grasp.hand_points.to_numpy(),
                                       rtol=0, atol=1e-9)
    assert _plain(a) == _plain(b)          # the cache changes no bit of the model


def test_demos_added_one_by_one_give_the_model_learned_from_scratch():
    for style in ("place_spoon", "tray"):
        demos = make(style, 6, seed=3)
        cache = LearnCache()
        for n in range(1, 7):
            before = cache.computed["prep"]
            inc = learn(demos[:n], cache=cache)
            cache.sweep()
            assert cache.computed["prep"] - before == 1, "only the new demo is preprocessed again"
        _assert_same(inc, learn(demos))
        assert any(e.kind == "grasp" for e in inc.edges) and sum(len(e.constraints) for e in inc.edges) >= 2
    assert inc.coordination.strategy == "tightly_coupled_symmetric"     # the tray: both hands, grasp pairs


def test_a_changed_setting_or_trajectory_is_not_served_from_the_cache():
    demos = make("place_spoon", 6, seed=4)
    cache = LearnCache()
    learn(demos, cache=cache)
    cache.sweep()
    other = Settings()
    other.preprocess.smooth_window = 7                  # changes every demo's smoothed trajectory
    other.pce.p2p_spread = 0.2
    before = cache.computed["prep"]
    _assert_same(learn(demos, other, cache=cache), learn(demos, other))
    assert cache.computed["prep"] - before == 6
    assert cache.sweep() > 0                            # the entries of the old settings are dropped

    replaced = list(demos)                              # demo 2 sent again with another trajectory
    new = make("place_spoon", 7, seed=9)[6]
    replaced[2] = dataclasses.replace(new, demo=demos[2].demo)
    before = cache.computed["prep"]
    _assert_same(learn(replaced, other, cache=cache), learn(replaced, other))
    assert cache.computed["prep"] - before == 1

    moved = replaced[4]                                 # the same Demo object with one array swapped
    moved.points = dict(moved.points, plate=moved.points["plate"] + np.array([0.01, 0.0, 0.0]))
    before = cache.computed["prep"]
    _assert_same(learn(replaced, other, cache=cache), learn(replaced, other))
    assert cache.computed["prep"] - before == 1


def test_the_core_keeps_a_cache_per_task_and_sweeps_it(tmp_path):
    core = LearnerCore(DemoStore(tmp_path))
    demos = make("place_spoon", 5, seed=5)
    for d in demos:
        core.add(d)
        up = core.relearn(d.task)
    cache = core.caches[demos[0].task]
    assert cache.computed["prep"] == 5 and cache.hits > 0
    _assert_same(up.model, learn(demos))
    core.store.reject(demos[0].task, demos[1].demo, "test")   # a demo leaves: its entries go at the next sweep
    kept = len(cache)
    core.relearn(demos[0].task)
    assert len(cache) < kept
