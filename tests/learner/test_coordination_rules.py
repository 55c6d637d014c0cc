"""Coordination strategy rules, truncation and graph levels on small graphs."""
import numpy as np
import pytest

from bikvil_learner.coordination import coordinate, symmetric_fraction
from bikvil_learner.settings import CoordinationSettings
from bikvil_learner.truncation import levels, truncate


def test_unimanual_and_no_grasp():
    s = coordinate({"left_hand": "spoon"}, [("plate", "spoon")], {})
    assert s.strategy == "uncoordinated_unimanual" and s.dominant == "left_hand"
    assert coordinate({}, [], {}).strategy == "uncoordinated_unimanual"


def test_loosely_coupled_by_direct_constraint_master_hand_non_dominant():
    s = coordinate({"left_hand": "spoon", "right_hand": "plate"}, [("plate", "spoon"), ("virtual_spoon", "plate")],
                   {"plate": 1, "spoon": 2})
    assert (s.strategy, s.dominant, s.non_dominant) == ("loosely_coupled", "left_hand", "right_hand")
    s = coordinate({"left_hand": "cup", "right_hand": "kettle"}, [("cup", "kettle")], {})
    assert (s.dominant, s.non_dominant) == ("right_hand", "left_hand")


def test_loosely_coupled_by_shared_master():
    s = coordinate({"left_hand": "cutboard", "right_hand": "pan"}, [("potmat", "cutboard"), ("potmat", "pan")],
                   {"cutboard": 1, "pan": 1})
    assert s.strategy == "loosely_coupled"


def test_uncoordinated_bimanual_when_masters_differ():
    s = coordinate({"left_hand": "spoon", "right_hand": "banana"}, [("plate", "spoon"), ("tablemat", "banana")], {})
    assert s.strategy == "uncoordinated_bimanual" and s.dominant is None


def test_symmetric_needs_same_object_and_steady_hand_distance():
    g = {"left_hand": "tray", "right_hand": "tray"}
    assert coordinate(g, [("tablemat", "tray")], {}, symmetric=0.9).strategy == "tightly_coupled_symmetric"
    assert coordinate(g, [("tablemat", "tray")], {}, symmetric=0.1).strategy == "loosely_coupled"
    T = 30
    s = np.linspace(0, 1, T)[None, :, None, None]
    left = np.zeros((2, T, 21, 3)) + s * np.array([0.3, 0, 0])
    right = left + np.array([0, 0.4, 0])
    travel = np.ones((2, T), bool)
    st = CoordinationSettings()
    assert symmetric_fraction(left, right, travel, 9, st) == 1.0
    apart = left + np.array([0, 0.4, 0]) + s * np.array([0, 0.5, 0])
    assert symmetric_fraction(left, apart, travel, 9, st) == 0.0


def test_truncation_removes_every_empty_pair_and_frees_masters():
    pairs = {("virtual_plate", "plate"): [], ("virtual_spoon", "plate"): [1], ("plate", "spoon"): [1],
             ("virtual_plate", "spoon"): [], ("virtual_spoon", "spoon"): [], ("tablemat", "cup"): []}
    kept, free = truncate(pairs, ["plate", "spoon", "cup"])
    assert set(kept) == {("virtual_spoon", "plate"), ("plate", "spoon")}
    assert free == ["cup"]


def test_levels_longest_path_and_cycle_error():
    lv = levels([("vs", "plate"), ("plate", "spoon"), ("vs", "spoon"), ("spoon", "left_hand")], ["vs"])
    assert lv == {"vs": 0, "plate": 1, "spoon": 2, "left_hand": 3}
    with pytest.raises(ValueError, match="cycle"):
        levels([("a", "b"), ("b", "a")], ["a", "b"])


def test_prune_redundant_pairs_given_a_static_real_master():
    from bikvil_learner.truncation import prune_redundant
    pr = {"p2p": 0, "p2P": 1}.__getitem__
    kept = {("tablemat", "banana"): ["p2p"], ("plate", "banana"): ["p2P"], ("virtual_banana", "banana"): ["p2p"],
            ("spoon", "banana"): ["p2P"], ("virtual_spoon", "spoon"): ["p2P"], ("plate", "spoon"): ["p2P"],
            ("pan", "cutboard"): ["p2P"]}
    out = prune_redundant(kept, {"tablemat", "plate"}, {"virtual_banana", "virtual_spoon"}, pr)
    assert set(out) == {("tablemat", "banana"), ("plate", "spoon"), ("pan", "cutboard")}
