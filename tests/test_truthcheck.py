"""The main job's check of the perceived HMSR graph against the ground-truth one (pure, on synthetic truth)."""
import copy

import pytest

import bikvil_synth  # noqa: F401

from bikvil_cli.truthcheck import compare, describe, truth_model  # noqa: E402


def test_a_model_equals_itself_and_a_lost_grasp_is_named():
    truth = truth_model("place_spoon_1", seed=0, n_demos=4)
    same = compare(truth, truth)
    assert same["equal"] and same["object_edges_equal"] and same["grasps_equal"] and same["coordination_equal"]
    assert describe(same) == "equal to the ground-truth graph"
    perceived = copy.deepcopy(truth)
    perceived.edges = [e for e in perceived.edges if not (e.kind == "grasp" and e.slave == "left_hand")]
    perceived.coordination.strategy = "uncoordinated_unimanual"
    c = compare(perceived, truth)
    assert not c["equal"] and c["object_edges_equal"] and not c["grasps_equal"] and not c["coordination_equal"]
    assert c["missing_edges"] == ["left_hand->spoon"] and c["extra_edges"] == []
    assert "missing left_hand->spoon" in describe(c) and "strategy uncoordinated_unimanual" in describe(c)


def test_an_equal_graph_names_the_edges_whose_constraint_types_differ():
    truth = truth_model("place_spoon_1", seed=0, n_demos=4)
    perceived = copy.deepcopy(truth)
    edge = next(e for e in perceived.edges if e.kind == "constraint" and e.constraints)
    key = f"{edge.slave}->{edge.master}"
    kept = edge.constraints[0].type
    edge.constraints = [c for c in edge.constraints if c.type == kept][:1]
    lost = sorted({c.type for e in truth.edges if f"{e.slave}->{e.master}" == key for c in e.constraints} - {kept})
    c = compare(perceived, truth)
    assert c["equal"]
    if lost:          # the edge had more than one type: the line says which
        assert describe(c) == (f"equal to the ground-truth graph (constraint types differ: {key} {kept} against "
                               f"{', '.join(sorted([kept, *lost]))})")
    edge.constraints = []
    c = compare(perceived, truth)
    assert f"{key} none against" in describe(c)


def test_only_the_demos_perception_delivered_are_learned_from_truth():
    assert truth_model("place_spoon_1", seed=0, n_demos=4, keep=["demo_000", "demo_002"]).n_demos == 2
    with pytest.raises(ValueError, match="no demos of place_spoon_1 left"):
        truth_model("place_spoon_1", seed=0, n_demos=2, keep=["demo_009"])
