"""The HMSR graph picture: layered layout (masters up, hands down), labels with counts, styled edges; the 3-D
constraint picture of a master."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from bikvil_proto import NDArray
from bikvil_proto.model import Constraint, Coordination, Edge, LocalFrame, ObjectNode, TaskModel, VMP, make_geometry
from learner.h4_demos import make_demos

from bikvil_learner import learn
from bikvil_learner import render
from bikvil_learner.render_constraints import draw_constraints, masters


DEFAULT = {"p2p": {"target": [0, 0, 0]}, "p2P": {"point": [0, 0, 0], "normal": [0, 0, 1]},
           "pose": {"position": [0, 0, 0], "rotation": [1, 0, 0, 0, 1, 0, 0, 0, 1]}}


def C(t, kp, **geo):
    return Constraint(priority=0, keypoint=max(kp, 0), frame=0, geometry=make_geometry(t, geo or DEFAULT[t]))


def place_model():
    return TaskModel(
        task="place_spoon_1", n_demos=5,
        objects=[ObjectNode(name="table", kind="object", static=True, level=0),
                 ObjectNode(name="virtual_plate", kind="virtual", static=True, level=0, source="plate"),
                 ObjectNode(name="plate", kind="object", level=1), ObjectNode(name="spoon", kind="object", level=2),
                 ObjectNode(name="left_hand", kind="hand", level=3), ObjectNode(name="right_hand", kind="hand", level=2)],
        edges=[Edge(master="table", slave="plate", kind="constraint", constraints=[C("p2p", 1), C("p2p", 5)]),
               Edge(master="plate", slave="spoon", kind="constraint",
                    constraints=[C("p2p", 1), C("p2P", 2), C("p2P", 3)]),
               Edge(master="virtual_plate", slave="spoon", kind="constraint", constraints=[C("p2P", 1)]),
               Edge(master="spoon", slave="left_hand", kind="grasp"),
               Edge(master="plate", slave="right_hand", kind="grasp")],
        coordination=Coordination(strategy="loosely_coupled", dominant="left_hand", non_dominant="right_hand"))


def test_label_counts_in_priority_order():
    assert render.constraint_label(["p2P", "p2p", "p2p"]) == "2×p2p, p2P"
    assert render.constraint_label(["pose"]) == "pose"
    assert render.node_label("virtual_plate") == "virtual\nplate"


def test_layout_masters_on_top_hands_at_the_bottom():
    pos = render.layout(place_model())
    y = {n: p[1] for n, p in pos.items()}
    assert y["table"] == y["virtual_plate"] > y["plate"] > y["spoon"] > y["left_hand"] == y["right_hand"]
    assert pos["table"][0] != pos["virtual_plate"][0] and pos["left_hand"][0] != pos["right_hand"][0]


def _svg_texts(path):
    root = ET.parse(path).getroot()
    return " ".join(t for t in root.itertext())


def test_graph_svg_has_every_node_and_label(tmp_path):
    out = render.draw_graph(place_model(), tmp_path / "g.svg")
    svg = out.read_text()
    assert svg.startswith("<?xml") and "<svg" in svg
    # matplotlib writes text as glyph paths; the labels are kept in comments / ids of the text groups
    for s in ("table", "virtual", "spoon", "2×p2p", "p2p, 2×p2P", "grasp", "loosely coupled"):
        assert s in svg, s
    assert "#f08a00" in svg                                  # orange grasp edges
    assert render.draw_graph(place_model(), tmp_path / "g2.svg").read_bytes() == svg.encode()  # reproducible


def test_symmetric_edge_and_png(tmp_path):
    m = TaskModel(task="lift_box", n_demos=3,
                  objects=[ObjectNode(name="table", kind="object", static=True),
                           ObjectNode(name="box", kind="object", level=1),
                           ObjectNode(name="left_hand", kind="hand", level=2),
                           ObjectNode(name="right_hand", kind="hand", level=2)],
                  edges=[Edge(master="table", slave="box", kind="constraint", constraints=[C("pose", -1)]),
                         Edge(master="box", slave="left_hand", kind="grasp"),
                         Edge(master="box", slave="right_hand", kind="grasp")],
                  coordination=Coordination(strategy="tightly_coupled_symmetric",
                                            symmetric_pairs=[["left_hand", "right_hand"]]))
    svg = render.draw_graph(m, tmp_path / "s.svg").read_text()
    assert "symmetric" in svg and "#8e3bb5" in svg
    png = render.draw_graph(m, tmp_path / "s.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_constraints_3d_of_a_learned_model(tmp_path):
    model = learn(make_demos(6))
    ms = masters(model)
    assert "plate" in ms
    for m in ms:
        out = draw_constraints(model, m, tmp_path / f"c_{m}.png")
        assert out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="masters: "):
        draw_constraints(model, "nothing", tmp_path / "x.png")


def test_constraints_3d_every_geometry(tmp_path):
    canon = np.random.default_rng(0).uniform(-0.1, 0.1, (100, 3))
    nb = list(range(10))
    frame = LocalFrame(master="plate", index=0, neighbours=nb, local_coords=NDArray.from_numpy(canon[nb] - canon[0]))
    vmp = VMP(centres=list(np.linspace(1.2, -0.2, 20)), width=0.1, weights=NDArray.from_numpy(np.zeros((20, 3))),
              start=[0.2, 0.2, 0.2], goal=[0.0, 0.0, 0.0])
    grid = np.stack(np.meshgrid(np.linspace(0, 0.1, 4), np.linspace(0, 0.1, 5), indexing="ij"), -1).reshape(-1, 2)
    cons = [C("p2p", 1, target=[0, 0, 0]), C("p2l", 2, point=[0, 0, 0], direction=[1, 0, 0]),
            C("p2P", 3, point=[0, 0, 0], normal=[0, 0, 1]), C("p2c", 4, curve=[[0, 0, 0], [0.05, 0.02, 0], [0.1, 0, 0]]),
            C("p2S", 5, surface=np.c_[grid, np.zeros(20)].tolist(), grid=[4, 5]),
            C("pose", 0, position=[0, 0, 0.1], rotation=np.eye(3).ravel().tolist())]
    cons[0].vmp = vmp
    m = TaskModel(task="t", n_demos=10, objects=[ObjectNode(name="plate", kind="object", static=True),
                                                 ObjectNode(name="spoon", kind="object", level=1)],
                  edges=[Edge(master="plate", slave="spoon", kind="constraint", constraints=cons)],
                  coordination=Coordination(strategy="uncoordinated_unimanual"), frames=[frame],
                  canonical={"plate": NDArray.from_numpy(canon.astype(np.float32))})
    out = draw_constraints(m, "plate", tmp_path / "all.png")
    assert out.read_bytes()[:4] == b"\x89PNG"
