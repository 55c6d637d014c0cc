"""Bi-KAC core on hand-made task models with the kinematic plant."""
import numpy as np
import pytest

import handmade as hm
from bikvil_controller.bikac import BiKAC, BiKACSettings
from bikvil_controller.constraints import LocalConstraint, closest_on_polyline
from bikvil_controller.plants import KinematicPlant
from bikvil_controller.robot import Robot
from bikvil_controller.runner import run_offline
from bikvil_controller.taskplan import PlanError
from bikvil_controller.vmp import VMPEval
from bikvil_proto.model import Constraint, make_geometry


CURVE = [[-0.1, 0.0, 0.1], [0.0, 0.05, 0.13], [0.1, 0.0, 0.1]]
SURFACE = [[u, v, 0.1] for u in (-0.1, 0.0, 0.1) for v in (-0.1, 0.0, 0.1)]  # a flat patch 0.1 m above


@pytest.fixture(scope="module")
def robot():
    return Robot()


def _run(robot, model, world, **kw):
    plant = KinematicPlant(robot.lower, robot.upper)
    seen = {"limits_ok": True, "phases": set()}

    def check(c, res, p):
        seen["limits_ok"] &= bool(np.all(p.q >= robot.lower - 1e-9) and np.all(p.q <= robot.upper + 1e-9)
                                  and np.all(np.abs(res.dq) <= robot.vmax + 1e-6))
        seen["phases"] |= set(res.phase.values())

    c = run_offline(robot, model, world, plant, BiKACSettings(**kw), on_step=check)
    return c, seen


def _keypoint_local(c, obj, kp, master):
    fr = c.model.frames[0]
    from bikvil_controller.constraints import frame_pose
    R, o = frame_pose(fr, c.world.points(master))
    return R.T @ (c.world.points(obj)[kp] - o)


@pytest.mark.parametrize("ctype,geom,check", [
    ("p2p", {"target": [0.0, 0.0, 0.1]}, lambda x: np.linalg.norm(x - [0, 0, 0.1])),
    ("p2l", {"point": [0.0, 0.0, 0.1], "direction": [1.0, 0.0, 0.0]}, lambda x: np.linalg.norm(x[1:] - [0, 0.1])),
    ("p2P", {"point": [0.0, 0.0, 0.12], "normal": [0.0, 0.0, 1.0]}, lambda x: abs(x[2] - 0.12)),
    ("p2c", {"curve": CURVE}, lambda x: np.linalg.norm(x - closest_on_polyline(x, np.array(CURVE)))),
    ("p2S", {"surface": SURFACE, "grid": [3, 3]}, lambda x: abs(x[2] - 0.1) + max(0, abs(x[0]) - 0.1)),
])
def test_unimanual_constraints_converge(robot, ctype, geom, check):
    model, world = hm.unimanual(ctype, geom)
    c, seen = _run(robot, model, world)
    assert not c.failed and all(p == "done" for p in c.phase.values())
    assert seen["limits_ok"]
    assert {"approach", "grasp", "transport", "release", "retreat", "done"} <= seen["phases"]
    assert check(_keypoint_local(c, "cube", 0, "plate")) < 0.006


def test_pose_constraint_free_master(robot):
    model, world, R = hm.pose_model()
    start = world.initial_pose["cube"].copy()
    c, seen = _run(robot, model, world)
    assert not c.failed and seen["limits_ok"]
    end = world.objects["cube"].pose
    # the cube's frame (origin = object origin here) moved by the goal pose relative to its start
    assert np.linalg.norm(start[:3, :3].T @ (end[:3, 3] - start[:3, 3]) - [0, -0.12, 0.05]) < 0.01
    rel = start[:3, :3].T @ end[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(rel.T @ R) - 1) / 2, -1, 1))) < 3


def test_coordination_master_moves_slave_targets(robot):
    """The right hand carries the plate (pose constraint); the left hand's cube target moves with it."""
    model, world = hm.coordinated()
    c, seen = _run(robot, model, world)
    assert not c.failed and seen["limits_ok"]
    plate0, plate1 = world.initial_pose["plate"][:3, 3], world.objects["plate"].pose[:3, 3]
    assert np.linalg.norm(plate1 - plate0) > 0.1  # the master moved
    assert np.linalg.norm(_keypoint_local(c, "cube", 0, "plate") - [0, 0, 0.1]) < 0.01  # slave followed it


def test_coordination_targets_shift_within_a_cycle(robot):
    model, world = hm.coordinated()
    c = BiKAC(robot, model, world)
    task = c.plans["left"].tasks[0]
    from bikvil_controller.constraints import frame_pose
    _, o0 = frame_pose(task.frame, world.points("plate"), task.frame_coords)
    world.objects["plate"].pose[:3, 3] += [0.05, 0.0, 0.02]
    _, o1 = frame_pose(task.frame, world.points("plate"), task.frame_coords)
    assert o1 - o0 == pytest.approx([0.05, 0, 0.02])


def test_plan_errors_are_clear(robot):
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    model.edges[1].constraints[0].keypoint = 999
    with pytest.raises(PlanError, match="keypoint 999"):
        BiKAC(robot, model, world)
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    model.edges[1].constraints[0].frame = 5
    with pytest.raises(PlanError, match="frame 5"):
        BiKAC(robot, model, world)
    with pytest.raises(ValueError, match="direction"):   # typed geometry: refused when the message is built
        hm.unimanual("p2l", {"point": [0, 0, 0.1]})
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    model.edges[1].constraints[0].vmp = hm.simple_vmp([0, 0], [0, 0], dim=2)
    with pytest.raises(PlanError, match=r"vmp.weights shape \[20, 2\]"):
        BiKAC(robot, model, world)
    model, world = hm.unimanual("p2p", {"target": [0, 0, 0.1]})
    model.edges.pop(0)  # no grasp edge
    with pytest.raises(ValueError, match="no grasp edge"):
        BiKAC(robot, model, world)


def test_vmp_hits_new_start_and_goal():
    vmp = hm.simple_vmp([0, 0, 0], [0.1, 0, 0], bump=0.05)
    v = VMPEval(vmp, np.array([0.3, 0.2, 0.1]), np.array([0.0, 0.0, 0.0]))
    assert v(1.0) == pytest.approx([0.3, 0.2, 0.1]) and v(0.0) == pytest.approx([0, 0, 0], abs=1e-12)
    assert v(0.5)[2] > 0.05 + 0.1 * 0.5 - 0.01  # the learned lift survives
    eps = 1e-6
    assert (v(0.4 + eps) - v(0.4 - eps)) / (2 * eps) == pytest.approx(v.ds(0.4), abs=1e-5)


def test_curve_and_surface_residuals():
    c = LocalConstraint(Constraint(priority=2, keypoint=0, frame=0,
                                   geometry=make_geometry("p2c", {"curve": [[0, 0, 0], [1, 0, 0], [1, 1, 0]]})))
    assert c.residual(np.array([0.5, 0.3, 0.0])) == pytest.approx([0, 0.3, 0])
    assert closest_on_polyline(np.array([1.4, 0.5, 0]), c.curve) == pytest.approx([1, 0.5, 0])
    g = np.stack(np.meshgrid(np.linspace(0, 1, 3), np.linspace(0, 1, 3), indexing="ij"), -1).reshape(-1, 2)
    s = LocalConstraint(Constraint(priority=2, keypoint=0, frame=0,
                                   geometry=make_geometry("p2S", {"surface": np.c_[g, np.zeros(9)].tolist(),
                                                                  "grid": [3, 3]})))
    assert s.residual(np.array([0.3, 0.6, 0.2])) == pytest.approx([0, 0, 0.2])
