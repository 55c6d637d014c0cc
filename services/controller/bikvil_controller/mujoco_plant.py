"""MuJoCo plant: the sanitised ARMAR-6 URDF in MuJoCo (headless, CPU), same joint order as the controller.

- robot: position actuators (kp, kv) on all 17 joints, gravity compensated, its collision meshes touch
  nothing (contype 2, conaffinity 0: the controller owns the arm motion; contacts are objects ↔ table/objects);
- objects: free bodies whose collision shape is the convex hull of their mesh (or keypoints), on a table;
- grasps: one weld equality per (hand, object), switched on at run time with the relative pose at that
  moment, off at release (the object then falls onto the table under gravity); a held object collides with
  the table only (convex hulls would turn a plate into a solid disc).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

from .robot import NQ, SIDES, URDF_JOINT_NAMES, Robot, sanitise_urdf, urdf_path
from .world import World

_HAND_BODY = {"left": "hand_fixed_r0", "right": "hand_fixed_r1"}
#: collision bit of a held object: it touches the table but not the other objects (their convex hulls would
#: make a plate a solid disc that a spoon lowered onto its floor knocks over)
_HELD = 4


@dataclass
class MujocoSettings:
    """MuJoCo plant settings."""

    #: physics time step, s
    timestep: float = 0.002
    #: position gain of the joint actuators, N·m/rad (N/m for the torso)
    kp: float = 2000.0
    #: velocity gain of the joint actuators, N·m·s/rad
    kv: float = 80.0
    #: joint armature (reflected rotor inertia), kg·m²
    armature: float = 0.1
    #: object mass, kg
    object_mass: float = 0.3
    #: table top size (half x, half y), m, and thickness
    table_half: tuple[float, float] = (0.4, 0.7)
    table_thickness: float = 0.04
    #: table centre x in the robot base frame, m
    table_x: float = 0.65


def _fix_inertia(m: re.Match) -> str:
    d = dict(re.findall(r'(\w+)="([^"]*)"', m.group(0)))
    v = max(float(d.get("ixx", 0)), float(d.get("iyy", 0)), float(d.get("izz", 0)), 1e-3)
    return f'<inertia ixx="{v}" ixy="0" ixz="0" iyy="{v}" iyz="0" izz="{v}"/>'


def robot_spec() -> mujoco.MjSpec:
    """The ARMAR-6 URDF as an MjSpec (collision meshes, diagonal positive inertias, no body fusion)."""
    x = sanitise_urdf(urdf_path().read_text(), meshes="absolute")
    x = re.sub(r"<inertia [^>]*/>", _fix_inertia, x)
    x = x.replace('<robot name="main">', '<robot name="main"><mujoco><compiler discardvisual="true" '
                  'fusestatic="false" strippath="false"/></mujoco>', 1)
    return mujoco.MjSpec.from_string(x)


def _palette(i: int) -> list[float]:
    return [[0.85, 0.3, 0.2], [0.2, 0.5, 0.85], [0.3, 0.7, 0.35], [0.9, 0.75, 0.2], [0.6, 0.4, 0.8]][i % 5]


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


class MujocoPlant:
    """Physics plant; :meth:`set_world` (re)builds the model with the scene's objects."""

    name = "mujoco"

    def __init__(self, robot: Robot, settings: MujocoSettings | None = None):
        self.robot = robot
        self.s = settings or MujocoSettings()
        self.objects: list[str] = []
        self._build(None)

    # -- model -----------------------------------------------------------------------------------
    def _build(self, world: World | None) -> None:
        s = self.s
        spec = robot_spec()
        spec.option.timestep = s.timestep
        for b in spec.bodies:
            if b.name != "world":
                b.gravcomp = 1.0
        for g in spec.geoms:
            if g.contype == 0 and g.conaffinity == 0:
                continue  # URDF visual geoms: discarded by the compiler (discardvisual)
            # robot collision geoms: contype 2, conaffinity 0 → they touch nothing (objects/table are 1/1)
            g.contype, g.conaffinity = 2, 0
            g.group, g.rgba = 0, [0.75, 0.75, 0.78, 1.0]
        spec.worldbody.add_light(pos=[1.5, 0.0, 3.0], dir=[-0.4, 0.0, -1.0], diffuse=[0.8, 0.8, 0.8])
        spec.worldbody.add_light(pos=[-1.0, 1.5, 2.5], dir=[0.5, -0.5, -1.0], diffuse=[0.4, 0.4, 0.4])
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], rgba=[0.35, 0.38, 0.42, 1],
                                contype=2, conaffinity=0)
        for j in spec.joints:
            j.armature = s.armature
        for jn in URDF_JOINT_NAMES:
            a = spec.add_actuator(name=f"act_{jn}", target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.set_to_position(kp=s.kp, kv=s.kv)
        self.objects = []
        if world is not None:
            lows = [o.world_points()[:, 2].min() for o in world.objects.values()]
            top = float(min(lows))
            tb = spec.worldbody.add_body(name="table", pos=[s.table_x, 0, top - s.table_thickness / 2])
            tb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[*s.table_half, s.table_thickness / 2],
                        friction=[1.0, 0.01, 0.001], rgba=[0.55, 0.42, 0.3, 1], contype=1, conaffinity=1 | _HELD)
            for name, o in world.objects.items():
                verts = o.mesh_vertices if getattr(o, "mesh_vertices", None) is not None else o.points
                spec.add_mesh(name=f"mesh_{name}", uservert=np.asarray(verts, float).ravel().tolist())
                body = spec.worldbody.add_body(name=f"obj_{name}", pos=o.pose[:3, 3], quat=_quat(o.pose[:3, :3]))
                body.add_freejoint(name=f"free_{name}")
                rgb = getattr(o, "color", None)
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"mesh_{name}", mass=s.object_mass,
                              friction=[1.0, 0.01, 0.001], condim=4,
                              rgba=[*(rgb if rgb is not None else _palette(len(self.objects))), 1.0])
                for side in SIDES:
                    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name=f"weld_{side}_{name}",
                                      name1=_HAND_BODY[side], name2=f"obj_{name}",
                                      objtype=mujoco.mjtObj.mjOBJ_BODY, active=False)
                self.objects.append(name)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        names = tuple(self.model.joint(i).name for i in range(NQ))
        if names != URDF_JOINT_NAMES:
            raise RuntimeError(f"MuJoCo joint order {names} differs from the controller's")
        self.q_target = np.zeros(NQ)
        self.hands_closed = {sd: False for sd in SIDES}
        self.held: dict[str, str | None] = {sd: None for sd in SIDES}
        self.t = 0.0
        self._lag = 0.0          # commanded time not simulated yet, s
        self._body_ids: dict[str, int] = {}
        self.world = world

    def set_world(self, world: World, scene=None) -> None:
        """Rebuild the simulation with ``world``'s objects at their poses; keeps the robot configuration."""
        q, _ = self.read()
        self._build(world)
        self.reset(q)

    def reset(self, q: np.ndarray) -> None:
        self.data.qpos[:NQ] = q
        self.data.qvel[:] = 0.0
        self.q_target = np.asarray(q, float).copy()
        self.data.ctrl[:NQ] = self.q_target
        mujoco.mj_forward(self.model, self.data)

    # -- plant interface -------------------------------------------------------------------------
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[:NQ].copy(), self.data.qvel[:NQ].copy()

    def _set_weld(self, side: str, obj: str, on: bool) -> None:
        eq = self.model.equality(f"weld_{side}_{obj}").id
        if on:
            b1, b2 = self.model.body(_HAND_BODY[side]).id, self.model.body(f"obj_{obj}").id
            R1 = self.data.xmat[b1].reshape(3, 3)
            R2 = self.data.xmat[b2].reshape(3, 3)
            rel_p = R1.T @ (self.data.xpos[b2] - self.data.xpos[b1])
            # weld data: anchor(3), relpose pos(3) + quat(4) of body2 in body1's frame, torquescale
            self.model.eq_data[eq, 0:3] = 0.0
            self.model.eq_data[eq, 3:6] = rel_p
            self.model.eq_data[eq, 6:10] = _quat(R1.T @ R2)
            self.model.eq_data[eq, 10] = 1.0
        self.data.eq_active[eq] = 1 if on else 0
        g = self.model.body(f"obj_{obj}").geomadr[0]
        self.model.geom_contype[g], self.model.geom_conaffinity[g] = (_HELD, 0) if on else (1, 1)

    def _nearest_object(self, side: str) -> str | None:
        if not self.objects:
            return None
        hb = self.model.body(_HAND_BODY[side]).id
        d = [np.linalg.norm(self.data.xpos[self.model.body(f"obj_{n}").id] - self.data.xpos[hb]) for n in self.objects]
        return self.objects[int(np.argmin(d))]

    def command(self, dq: np.ndarray, dt: float, hands_closed: dict[str, bool], grasped: dict | None = None) -> None:
        """Integrate the velocity command into position targets and simulate ``dt`` seconds; closing a hand
        welds the object the controller grasps (``grasped``: side → object) or the nearest one."""
        for side in SIDES:
            want = bool(hands_closed.get(side, False))
            if want and not self.hands_closed[side]:
                obj = (grasped or {}).get(side) or self._nearest_object(side)
                if obj is not None:
                    self._set_weld(side, obj, True)
                    self.held[side] = obj
            elif not want and self.hands_closed[side] and self.held[side] is not None:
                self._set_weld(side, self.held[side], False)
                self.held[side] = None
            self.hands_closed[side] = want
        self.q_target = np.clip(self.q_target + np.asarray(dq, float) * dt, self.robot.lower, self.robot.upper)
        self.data.ctrl[:NQ] = self.q_target
        # simulated time follows the commands exactly: a control period shorter than the physics step (1 kHz
        # control, 2 ms steps) steps every other command; a longer one steps several times
        self._lag += dt
        n = int(self._lag / self.s.timestep + 1e-9)
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        self._lag -= n * self.s.timestep
        self.t += n * self.s.timestep

    def halt(self) -> None:
        """Hold the current position (targets ← measured, zero velocity)."""
        self.q_target = self.data.qpos[:NQ].copy()
        self.data.ctrl[:NQ] = self.q_target
        self.data.qvel[:NQ] = 0.0

    def object_pose(self, name: str) -> np.ndarray:
        """Ground-truth 4×4 pose of an object (robot base frame)."""
        b = self._body_ids.get(name)
        if b is None:
            b = self._body_ids[name] = self.model.body(f"obj_{name}").id
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b]
        return T

    def close(self) -> None:
        pass
