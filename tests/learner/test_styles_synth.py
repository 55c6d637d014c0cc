"""Every task style of the synthetic world (bikvil_synth, ground-truth trajectories) against the paper's
expectations (bikvil_synth.expectations: Tables I/II, Fig. 1): grasps, coordination, dominant hand, master
choice, required and forbidden pairs; and §VI-A's compaction from place-spoon style 1 to style 2.

Deviations that come from the synthetic data, not the learner, would be marked xfail with the reason (none now).
"""
import functools

import pytest

import bikvil_synth.expectations as synth
from bikvil_synth.truth import to_demo            # noqa: E402
from bikvil_synth.world import TASKS, generate    # noqa: E402

from bikvil_learner import learn                  # noqa: E402

N = 6

#: (task, check) -> why the synthetic data makes the paper's expectation fail. Empty: since the synthetic world's
#: revision (plate heading held in style 4, cup lifted in pouring, planar end poses) every style meets the paper.
DATA_LIMITS: dict[tuple[str, str], str] = {}


@functools.lru_cache(maxsize=None)
def _model(task, n=N):
    return learn([to_demo(sd) for sd in generate(task, n, seed=0)])


def _check(task, what):
    if (task, what) in DATA_LIMITS:
        pytest.xfail(DATA_LIMITS[(task, what)])


def _cons(m):
    return {(e.slave, e.master): {c.type for c in e.constraints} for e in m.edges if e.kind == "constraint"}


@pytest.mark.parametrize("task", TASKS)
def test_grasps_coordination_and_dominant_hand(task):
    m, ex = _model(task), synth.expected(task, N)
    assert {(e.slave, e.master) for e in m.edges if e.kind == "grasp"} == ex["grasps"]
    assert m.coordination.strategy == ex["strategy"]
    _check(task, "dominant")
    assert m.coordination.dominant == ex["dominant"]


@pytest.mark.parametrize("task", TASKS)
def test_forbidden_pairs_are_absent(task):
    """Includes the master choice: never spoon over plate, never the kettle over the cup."""
    m, ex = _model(task), synth.expected(task, N)
    _check(task, "not_edges")
    assert not set(_cons(m)) & ex["not_edges"]


@pytest.mark.parametrize("task", TASKS)
def test_required_pairs_are_found(task):
    m, ex = _model(task), synth.expected(task, N)
    _check(task, "edges")
    assert ex["edges"] <= set(_cons(m))
    statics = {o.name for o in m.objects if o.static and o.kind == "object"}
    assert ex["static"] <= statics


def test_more_variation_makes_place_spoon_more_compact():
    """§VI-A: plates starting above the table (style 2) remove the redundant pairs with the virtual plate."""
    one, two = _cons(_model("place_spoon_1")), _cons(_model("place_spoon_2"))
    assert any(m == "virtual_plate" for _, m in one)
    assert not any(m == "virtual_plate" for _, m in two)
    assert len(two) < len(one)
