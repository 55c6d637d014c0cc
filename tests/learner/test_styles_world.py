"""Task styles of the paper on the learner's own scripted world (tests/learner/test_core_world.py).

Expectations written out from the paper (Tables I/II, Fig. 1, §VI-A); the graph is compared as
{(slave, master): constraint types}, grasps as {hand: object}.
"""
import pytest

from bikvil_learner import learn
from learner.test_core_world import make


def _graph(m):
    cons = {(e.slave, e.master): {c.type for c in e.constraints} for e in m.edges if e.kind == "constraint"}
    grasps = {e.slave: e.master for e in m.edges if e.kind == "grasp"}
    return cons, grasps


@pytest.fixture(scope="module")
def models():
    return {s: learn(make(s, 6)) for s in ("place_spoon", "place_spoon_above", "tray", "pour", "unimanual", "two_tasks")}


def test_place_spoon_plate_is_master_and_loosely_coupled(models):
    cons, grasps = _graph(models["place_spoon"])
    assert grasps == {"left_hand": "spoon", "right_hand": "plate"}
    assert "p2p" in cons[("spoon", "plate")]                               # spoon head on the plate centre
    assert ("plate", "spoon") not in cons                                  # never the other way round
    assert "p2p" in cons[("plate", "virtual_spoon")]                       # plate brought to the spoon
    assert "p2P" in cons[("plate", "virtual_plate")]                       # plate slides on the table
    c = models["place_spoon"].coordination
    assert (c.strategy, c.dominant, c.non_dominant) == ("loosely_coupled", "left_hand", "right_hand")


def test_more_variation_makes_the_graph_more_compact(models):
    """§VI-A: plates taken from various heights (style 2) remove the redundant pairs with the virtual plate."""
    one, _ = _graph(models["place_spoon"])
    two, grasps = _graph(models["place_spoon_above"])
    assert any(m == "virtual_plate" for _, m in one)
    assert not any(m == "virtual_plate" for _, m in two)
    assert set(two) < set(one)
    assert "p2p" in two[("spoon", "plate")] and "p2p" in two[("plate", "virtual_spoon")]
    assert models["place_spoon_above"].coordination.non_dominant == "right_hand"
    assert "virtual_plate" not in {o.name for o in models["place_spoon_above"].objects}


def test_serving_tray_symmetric_with_p2p_on_tablemat(models):
    cons, grasps = _graph(models["tray"])
    assert grasps == {"left_hand": "tray", "right_hand": "tray"}
    assert set(cons) == {("tray", "tablemat")} and "p2p" in cons[("tray", "tablemat")]
    c = models["tray"].coordination
    assert c.strategy == "tightly_coupled_symmetric" and c.symmetric_pairs == [["left_hand", "right_hand"]]
    assert {o.name: o.static for o in models["tray"].objects}["tablemat"]


def test_pouring_cup_not_kettle_is_master(models):
    cons, grasps = _graph(models["pour"])
    assert grasps == {"left_hand": "kettle", "right_hand": "cup"}
    assert "p2p" in cons[("kettle", "cup")] and ("cup", "kettle") not in cons
    assert cons[("cup", "virtual_cup")] == {"pose"}                        # free moving master
    c = models["pour"].coordination
    assert (c.strategy, c.dominant, c.non_dominant) == ("loosely_coupled", "left_hand", "right_hand")
    lv = {o.name: o.level for o in models["pour"].objects}
    assert lv["virtual_cup"] == 0 and lv["cup"] == 1 and lv["kettle"] == 2 and lv["left_hand"] == 3


def test_unimanual_place_spoon(models):
    cons, grasps = _graph(models["unimanual"])
    assert grasps == {"left_hand": "spoon"}
    assert "p2p" in cons[("spoon", "plate")]
    assert models["unimanual"].coordination.strategy == "uncoordinated_unimanual"
    assert models["unimanual"].coordination.dominant == "left_hand"


def test_spoon_and_banana_uncoordinated_bimanual(models):
    """Table II, Pl_sp,ba: each hand group has its own master; the pair between the groups is truncated."""
    cons, grasps = _graph(models["two_tasks"])
    assert grasps == {"left_hand": "spoon", "right_hand": "banana"}
    assert "p2p" in cons[("spoon", "plate")] and "p2p" in cons[("banana", "tablemat")]
    assert ("spoon", "banana") not in cons and ("banana", "spoon") not in cons
    assert models["two_tasks"].coordination.strategy == "uncoordinated_bimanual"


def test_every_graph_is_a_dag_with_levels(models):
    for m in models.values():
        lv = {o.name: o.level for o in m.objects}
        for e in m.edges:
            assert lv[e.slave] > lv[e.master]
