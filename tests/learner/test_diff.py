"""model_diff: edges ``slave->master`` and constraints ``slave->master:type#keypoint`` that appeared or vanished."""
from bikvil_proto.model import Constraint, Coordination, Edge, TaskModel, make_geometry

GEO = {"p2p": {"target": [0, 0, 0]}, "p2l": {"point": [0, 0, 0], "direction": [1, 0, 0]},
       "p2P": {"point": [0, 0, 0], "normal": [0, 0, 1]}}

from bikvil_learner.diff import describe, is_empty, model_diff


def model(edges):
    return TaskModel(task="t", n_demos=3, objects=[], edges=edges,
                     coordination=Coordination(strategy="uncoordinated_unimanual"))


def c(t, kp):
    return Constraint(priority=0, keypoint=kp, frame=0, geometry=make_geometry(t, GEO[t]))


def test_first_model_everything_appears():
    new = model([Edge(master="plate", slave="spoon", kind="constraint", constraints=[c("p2p", 3), c("p2l", 7)]),
                 Edge(master="spoon", slave="left_hand", kind="grasp")])
    d = model_diff(None, new)
    assert d.edges_appeared == ["left_hand->spoon", "spoon->plate"] and d.edges_vanished == []
    assert d.constraints_appeared == ["spoon->plate:p2l#7", "spoon->plate:p2p#3"]


def test_appeared_and_vanished():
    old = model([Edge(master="plate", slave="spoon", kind="constraint", constraints=[c("p2p", 3)]),
                 Edge(master="virtual_plate", slave="spoon", kind="constraint", constraints=[c("p2P", 1)])])
    new = model([Edge(master="plate", slave="spoon", kind="constraint", constraints=[c("p2p", 3), c("p2P", 9)])])
    d = model_diff(old, new)
    assert d.edges_appeared == [] and d.edges_vanished == ["spoon->virtual_plate"]
    assert d.constraints_appeared == ["spoon->plate:p2P#9"]
    assert d.constraints_vanished == ["spoon->virtual_plate:p2P#1"]
    assert "-edge spoon->virtual_plate" in describe(d) and not is_empty(d)
    same = model_diff(new, new)
    assert is_empty(same) and describe(same) == "no change"
