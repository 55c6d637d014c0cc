"""Hand-made task models and scenes for the controller tests (no learner needed)."""
from __future__ import annotations

import numpy as np

from bikvil_proto.common import NDArray
from bikvil_proto.model import VMP, Constraint, Coordination, Edge, LocalFrame, ObjectNode, TaskModel, make_geometry
from bikvil_controller.world import TrackedObject, World


def box_points(size: float, n: int = 60, seed: int = 0) -> np.ndarray:
    """n points on the surface of a cube with edge ``size``, centred at 0 (object frame)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-size / 2, size / 2, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.sign(rng.uniform(-1, 1, n)) * size / 2
    return p


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, z]
    return T


def frame_on(master: str, pts: np.ndarray, index: int = 0, k: int = 12) -> LocalFrame:
    """A local frame on ``master`` at its object origin, from its first k points."""
    return LocalFrame(master=master, index=index, neighbours=list(range(k)),
                      local_coords=NDArray.from_numpy(pts[:k].astype(np.float64)))


def simple_vmp(start, goal, dim: int = 3, bump: float = 0.0) -> VMP:
    c = [float(x) for x in np.linspace(1.2, -0.2, 20)]
    w = np.zeros((20, dim))
    if dim > 2:
        w[8:12, 2] = bump  # a lift in the middle of the motion
    return VMP(centres=c, width=0.1, weights=NDArray.from_numpy(w), start=[float(v) for v in start],
               goal=[float(v) for v in goal],
               duration=2.0)


def unimanual(ctype: str, geometry: dict, side: str = "left", bump: float = 0.05):
    """``cube`` held by one hand, constrained to ``plate`` by one constraint of type ``ctype``."""
    cube, plate = box_points(0.05, seed=1), box_points(0.2, seed=2)
    plate[:, 2] *= 0.1
    frames = [frame_on("plate", plate)]
    hand = f"{side}_hand"
    goal = geometry.get("target", geometry.get("point", [0, 0, 0.1]))
    c = Constraint(priority=0, keypoint=0, frame=0, geometry=make_geometry(ctype, geometry),
                   vmp=simple_vmp([0, 0, 0], goal, bump=bump))
    model = TaskModel(
        task=f"handmade_{ctype}", n_demos=1,
        objects=[ObjectNode(name="plate", kind="object", static=True), ObjectNode(name="cube", kind="object", level=1),
                 ObjectNode(name=hand, kind="hand", level=2)],
        edges=[Edge(master="cube", slave=hand, kind="grasp"),
               Edge(master="plate", slave="cube", kind="constraint", constraints=[c])],
        coordination=Coordination(strategy="uncoordinated_unimanual", dominant=hand),
        frames=frames)
    y = 0.2 if side == "left" else -0.2
    world = World([
        TrackedObject("plate", "plate", plate, pose(0.55, 0.0, 0.85, yaw=0.3), np.zeros(3)),
        TrackedObject("cube", "cube", cube, pose(0.5, y, 0.88), np.array([0, 0, 0.025])),
    ])
    return model, world


def pose_model():
    """The cube moves to a pose relative to its own virtual object (a free master)."""
    cube = box_points(0.05, seed=1)
    frames = [frame_on("cube_virtual", cube)]
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # 90° about z
    c = Constraint(priority=0, keypoint=0, frame=0,
                   geometry=make_geometry("pose", {"position": [0.0, -0.12, 0.05], "rotation": R.ravel().tolist()}),
                   vmp=simple_vmp([0, 0, 0], [0.0, -0.12, 0.05]))
    model = TaskModel(
        task="handmade_pose", n_demos=1,
        objects=[ObjectNode(name="cube_virtual", kind="virtual", static=True),
                 ObjectNode(name="cube", kind="object", level=1), ObjectNode(name="left_hand", kind="hand", level=2)],
        edges=[Edge(master="cube", slave="left_hand", kind="grasp"),
               Edge(master="cube_virtual", slave="cube", kind="constraint", constraints=[c])],
        coordination=Coordination(strategy="uncoordinated_unimanual"), frames=frames)
    world = World([TrackedObject("cube", "cube", cube, pose(0.5, 0.25, 0.88), np.array([0, 0, 0.025]))])
    return model, world, R


def coordinated():
    """Right hand moves the plate by a pose constraint; left hand puts the cube 0.1 m above the plate."""
    cube, plate = box_points(0.05, seed=1), box_points(0.2, seed=2)
    plate[:, 2] *= 0.1
    frames = [frame_on("plate", plate, 0), frame_on("plate_virtual", plate, 1)]
    c_cube = Constraint(priority=0, keypoint=0, frame=0, geometry=make_geometry("p2p", {"target": [0, 0, 0.1]}),
                        vmp=simple_vmp([0, 0, 0], [0, 0, 0.1]))
    c_plate = Constraint(priority=0, keypoint=0, frame=1,
                         geometry=make_geometry("pose", {"position": [0.0, 0.15, 0.0],
                                                         "rotation": np.eye(3).ravel().tolist()}),
                         vmp=simple_vmp([0, 0, 0], [0.0, 0.15, 0.0]))
    model = TaskModel(
        task="handmade_coordinated", n_demos=1,
        objects=[ObjectNode(name="plate_virtual", kind="virtual", static=True),
                 ObjectNode(name="plate", kind="object", level=1), ObjectNode(name="cube", kind="object", level=2),
                 ObjectNode(name="left_hand", kind="hand", level=3),
                 ObjectNode(name="right_hand", kind="hand", level=2)],
        edges=[Edge(master="cube", slave="left_hand", kind="grasp"),
               Edge(master="plate", slave="right_hand", kind="grasp"),
               Edge(master="plate", slave="cube", kind="constraint", constraints=[c_cube]),
               Edge(master="plate_virtual", slave="plate", kind="constraint", constraints=[c_plate])],
        coordination=Coordination(strategy="loosely_coupled"), frames=frames)
    world = World([
        TrackedObject("plate", "plate", plate, pose(0.5, -0.2, 0.86), np.array([0, 0, 0.01])),
        TrackedObject("cube", "cube", cube, pose(0.5, 0.25, 0.88), np.array([0, 0, 0.025])),
    ])
    return model, world


def scene_of(world: World):
    """A Scene message with explicit points for a hand-made world (world frame = robot base)."""
    from bikvil_proto.controller import Scene, SceneObject

    return Scene(objects=[SceneObject(name=o.name, category=o.category, pose=o.pose.ravel().tolist(),
                                      points=NDArray.from_numpy(o.points), grasp_point=[float(v) for v in o.grasp_point])
                          for o in world.objects.values()],
                 base_from_world=np.eye(4).ravel().tolist())
