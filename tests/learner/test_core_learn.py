"""The learner end to end on the small scripted world: model contents, JSON export, few demos, progress."""
import json

import msgspec
import numpy as np

from bikvil_learner import LearnerError, Settings, learn, model_from_json, model_to_json
from bikvil_proto import decode, encode
from bikvil_proto.model import GEOMETRY, TaskModel
from learner.test_core_world import make


def _edges(m):
    return {(e.slave, e.master): sorted(c.type for c in e.constraints) for e in m.edges}


def test_model_is_consistent_and_json_has_the_issue_keys():
    calls = []
    m = learn(make("place_spoon", 6), progress=lambda stage, done, total: calls.append((stage, done, total)))
    stages = [c[0] for c in calls]
    for s in ("preprocess", "saliency", "grasp", "invariance", "constraints", "vmp", "coordination"):
        assert s in stages
    names = {o.name for o in m.objects}
    kinds = {o.name: o.kind for o in m.objects}
    assert kinds["left_hand"] == "hand" and kinds["plate"] == "object"
    assert all(kinds[n] == "virtual" for n in names if n.startswith("virtual_"))
    for e in m.edges:
        assert e.master in names and e.slave in names
        if e.kind == "constraint":
            assert e.constraints, "truncation leaves no empty pair"
        for c in e.constraints:
            fr = m.frames[c.frame]
            assert fr.master == e.master
            assert fr.local_coords.to_numpy().shape == (len(fr.neighbours), 3)
            assert c.vmp is not None and len(c.vmp.goal) == (6 if c.type == "pose" else 3)
            if c.type == "p2p":
                assert np.allclose(c.vmp.goal, c.geometry.target, atol=1e-6)
    lv = {o.name: o.level for o in m.objects}
    for e in m.edges:
        assert lv[e.slave] > lv[e.master]
    d = model_to_json(m)
    text = json.dumps(d)                                                      # plain JSON
    for k in ("task", "n_demos", "objects", "edges", "coordination"):
        assert k in d
    assert set(d["objects"][0]) >= {"name", "kind", "category", "static", "level"}
    c = next(c for e in d["edges"] for c in e["constraints"])
    assert set(c) >= {"priority", "keypoint", "frame", "geometry", "vmp"} and c["geometry"]["type"] in GEOMETRY
    assert set(d["coordination"]) >= {"strategy", "dominant", "non_dominant"}
    back = model_from_json(json.loads(text))
    assert _edges(back) == _edges(m) and back.frames[0].neighbours == m.frames[0].neighbours
    assert decode(encode(m), TaskModel).task == m.task


def test_grasp_edges_carry_the_hand_in_an_object_frame():
    m = learn(make("pour", 6))
    g = {e.slave: e for e in m.edges if e.kind == "grasp"}
    assert set(g) == {"left_hand", "right_hand"}
    hp = g["right_hand"].grasp.hand_points.to_numpy()
    assert hp.shape == (21, 3) and np.linalg.norm(hp[9]) < 0.2
    assert m.frames[g["right_hand"].grasp.frame].master == "cup"


def test_one_and_two_demos_give_grasps_and_pose_constraints():
    for n in (1, 2):
        m = learn(make("place_spoon", n))
        assert m.n_demos == n
        types = {c.type for e in m.edges for c in e.constraints}
        assert types == {"pose"}                                              # p2p needs 3 demos
        assert {(e.slave, e.master) for e in m.edges if e.kind == "grasp"} == {("left_hand", "spoon"),
                                                                               ("right_hand", "plate")}
        assert {e.slave for e in m.edges if e.kind == "constraint"} == {"plate", "spoon"}


def test_ten_demos_work_and_settings_are_recorded():
    st = Settings()
    st.pce.min_demos_p2c = 30
    m = learn(make("tray", 10), st)
    assert m.n_demos == 10 and m.settings["pce.min_demos_p2c"] == 30.0
    assert m.settings["grasp.contact_distance"] == 0.1
    assert m.scales["tray"] > 0.4


def test_model_from_json_rejects_bad_data():
    import pytest
    with pytest.raises(ValueError, match="task model JSON"):
        model_from_json({"task": "x"})
    with pytest.raises(ValueError):
        model_from_json([1, 2])
    assert issubclass(LearnerError, ValueError) and msgspec is not None


def test_no_hands_nothing_moving_and_very_short_demos():
    ds = make("place_spoon", 4)
    for d in ds:
        d.hands = {}
    m = learn(ds)
    assert not [e for e in m.edges if e.kind == "grasp"]
    assert m.coordination.strategy == "uncoordinated_unimanual" and m.coordination.dominant is None
    assert ("spoon", "plate") in {(e.slave, e.master) for e in m.edges}
    ds = make("unimanual", 3)
    for d in ds:
        d.points, d.canonical, d.categories = {"plate": d.points["plate"]}, {}, {}
        d.hands = {}
    m = learn(ds)
    assert m.edges == [] and json.dumps(model_to_json(m))
    ds = make("pour", 3)
    for d in ds:                                                   # three samples per demo: window clamps
        idx = [0, 25, 49]
        d.time = d.time[idx]
        d.points = {k: v[idx] for k, v in d.points.items()}
        d.hands = {k: v[idx] for k, v in d.hands.items()}
    m = learn(ds)
    assert {(e.slave, e.master) for e in m.edges if e.kind == "grasp"} == {("left_hand", "kettle"),
                                                                          ("right_hand", "cup")}


def test_redundant_pairs_pruning_is_a_setting():
    ds = make("two_tasks", 6)
    st = Settings()
    st.pce.prune_redundant = False
    loose = {(e.slave, e.master) for e in learn(ds, st).edges}
    tight = {(e.slave, e.master) for e in learn(ds).edges}
    assert tight < loose


def test_learning_is_deterministic():
    ds = make("pour", 5, seed=4)
    assert encode_model(learn(ds)) == encode_model(learn(ds))


def encode_model(m):
    d = model_to_json(m)
    d.pop("header", None)
    return json.dumps(d, sort_keys=True)
