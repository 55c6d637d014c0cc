"""ARMAR-6 kinematic model: the URDF of the PyPI package ``armar``, sanitised in memory, reduced to
the prismatic torso and two 8-DoF arms (platform fixed), with a TCP frame per hand.

Joint order (shared by controller, plants and bridge; ``JOINT_NAMES``)::

    0 torso | 1-8 left  Cla1 Sho1 Sho2 Sho3 Elb1 Elb2 Wri1 Wri2 | 9-16 right (same)

URDF names: ``arm_t12 .. arm_t8`` joints ``_r0`` = left arm (+y), ``_r1`` = right arm (−y); the robot
base frame has x forward, z up, origin on the floor under the platform centre.
Sho1, Sho3 and Elb2 are ``continuous`` in the URDF (nq = 2 in Pinocchio); they are converted to
revolute joints with wide limits ``±RobotSettings.continuous_limit``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

SIDES = ("left", "right")
ARM_JOINTS = ("Cla1", "Sho1", "Sho2", "Sho3", "Elb1", "Elb2", "Wri1", "Wri2")
_URDF_ARM = ("arm_t12", "arm_t23", "arm_t34", "arm_t45", "arm_t56", "arm_t67", "arm_t78", "arm_t8")
_SUFFIX = {"left": "r0", "right": "r1"}
JOINT_NAMES: tuple[str, ...] = ("torso",) + tuple(f"{s}_{j}" for s in SIDES for j in ARM_JOINTS)
URDF_JOINT_NAMES: tuple[str, ...] = ("torso_joint",) + tuple(
    f"{u}_joint_{_SUFFIX[s]}" for s in SIDES for u in _URDF_ARM)
UNLIMITED = ("Sho1", "Sho3", "Elb2")
NQ = len(JOINT_NAMES)


def arm_indices(side: str) -> np.ndarray:
    """Indices (into the joint order) of one arm's 8 joints."""
    k = SIDES.index(side)
    return np.arange(1 + 8 * k, 9 + 8 * k)


#: a comfortable pose: TCPs at (0.45, ±0.22, 1.0) m in the base frame, joints away from limits (IK once)
HOME_Q = np.array([0.0,
                   0.32, -1.631, 0.311, 1.908, 1.871, 0.294, -0.283, 0.219,
                   0.009, 1.55, 0.707, 1.102, 2.026, -0.332, 0.056, 0.232])


@dataclass
class RobotSettings:
    """Robot model settings."""

    #: robot name (key expressions, URDF file of the ``armar`` package)
    urdf_name: str = "armar6"
    #: limit (rad) given to the URDF's continuous joints (Sho1, Sho3, Elb2)
    continuous_limit: float = 2 * np.pi
    #: TCP offset (m) in the hand_fixed link frame (palm centre)
    tcp_offset: tuple[float, float, float] = (0.0, 0.0, 0.03)
    #: fraction of the URDF velocity limits the controller may use
    velocity_scale: float = 0.8
    #: joint acceleration limit, rad/s² (torso: m/s²). The ``armar`` URDF gives position, velocity and effort
    #: limits but no accelerations; 15 for every ARMAR-6 joint is what the URDF's authors use with it
    #: (github.com/translearn/safeMotions, robot_scene/robot_scene_base.py, ``MAX_ACCELERATIONS_ARMAR``)
    acceleration_limit: float = 15.0
    #: fraction of the acceleration limit the controller may use (QP bounds and halts)
    acceleration_scale: float = 0.8
    #: home joint configuration (controller joint order)
    home: tuple[float, ...] = field(default_factory=lambda: tuple(HOME_Q))


def urdf_path(name: str = "armar6") -> Path:
    """The URDF file shipped in the ``armar`` package."""
    from armar.urdf_provider import get_path_to_urdf_file

    return Path(get_path_to_urdf_file(name))


def mesh_root() -> Path:
    """Directory that ``package://armar/`` in the URDF refers to."""
    return urdf_path().parents[2]


def sanitise_urdf(text: str, continuous_limit: float = 2 * np.pi, meshes: str = "keep") -> str:
    """Fix what urdfdom / Pinocchio / MuJoCo reject or mis-handle in the community URDF.

    - ``rpy="a, b c"`` (a stray comma) → ``rpy="a b c"``;
    - ``continuous`` joints → ``revolute`` with limits ±``continuous_limit`` (nq = 1);
    - ``meshes``: "keep" leaves ``package://`` URIs, "absolute" makes them file paths, "strip" removes
      visual/collision elements (kinematics only).
    """
    def fix_rpy(m: re.Match) -> str:
        return 'rpy="%s"' % " ".join(m.group(1).replace(",", " ").split())

    text = re.sub(r'rpy="([^"]*)"', fix_rpy, text)

    def fix_joint(m: re.Match) -> str:
        body = m.group(0).replace('type="continuous"', 'type="revolute"')
        lim = f'lower="{-continuous_limit:.6f}" upper="{continuous_limit:.6f}" '
        return re.sub(r"<limit (?![^>]*lower=)", "<limit " + lim, body)

    text = re.sub(r'<joint [^>]*type="continuous".*?</joint>', fix_joint, text, flags=re.S)
    if meshes == "absolute":
        text = text.replace("package://armar/", str(mesh_root()) + "/")
    elif meshes == "strip":
        text = re.sub(r"<(visual|collision)>.*?</\1>", "", text, flags=re.S)
    elif meshes != "keep":
        raise ValueError(f"meshes must be keep, absolute or strip, not {meshes!r}")
    return text


class Robot:
    """Reduced ARMAR-6 model (Pinocchio): torso + two arms, TCP frames ``tcp_left`` / ``tcp_right``.

    ``q`` vectors are in :data:`JOINT_NAMES` order, which is also Pinocchio's order here.
    """

    def __init__(self, settings: RobotSettings | None = None):
        self.settings = settings or RobotSettings()
        text = sanitise_urdf(urdf_path(self.settings.urdf_name).read_text(), self.settings.continuous_limit,
                             meshes="strip")
        self.model = pin.buildModelFromXML(text)
        names = tuple(self.model.names[i] for i in range(1, self.model.njoints))
        if names != URDF_JOINT_NAMES or self.model.nq != NQ or self.model.nv != NQ:
            raise RuntimeError(f"unexpected ARMAR-6 URDF joints {names} (nq={self.model.nq})")
        self.tcp_frame: dict[str, int] = {}
        for side in SIDES:
            parent = self.model.getFrameId(f"hand_fixed_{_SUFFIX[side]}")
            f = self.model.frames[parent]
            place = f.placement * pin.SE3(np.eye(3), np.asarray(self.settings.tcp_offset, float))
            self.tcp_frame[side] = self.model.addFrame(
                pin.Frame(f"tcp_{side}", f.parentJoint, parent, place, pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.vmax = self.model.velocityLimit.copy() * self.settings.velocity_scale
        self.amax = np.full(NQ, self.settings.acceleration_limit * self.settings.acceleration_scale)
        self.home = np.asarray(self.settings.home, dtype=float)
        self._q = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics and Jacobians for ``q`` (call once per cycle)."""
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        self._q = q

    def tcp_pose(self, side: str) -> np.ndarray:
        """4×4 TCP → base transform at the last :meth:`update`."""
        return self.data.oMf[self.tcp_frame[side]].homogeneous.copy()

    def tcp_jacobian(self, side: str) -> np.ndarray:
        """6×17 Jacobian [v; ω] of the TCP, world-aligned axes at the TCP origin."""
        return pin.getFrameJacobian(self.model, self.data, self.tcp_frame[side], pin.LOCAL_WORLD_ALIGNED)

    def fk(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """TCP poses of both hands for ``q``."""
        q = np.asarray(q, dtype=float)
        pin.framesForwardKinematics(self.model, self.data, q)
        return {s: self.data.oMf[self.tcp_frame[s]].homogeneous.copy() for s in SIDES}

    def within_limits(self, q: np.ndarray, tol: float = 1e-6) -> bool:
        q = np.asarray(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def describe(self) -> list[dict]:
        """Joint table: name, URDF name, lower, upper, max velocity, max acceleration."""
        return [dict(name=n, urdf=u, lower=float(self.lower[i]), upper=float(self.upper[i]),
                     velocity=float(self.vmax[i]), acceleration=float(self.amax[i]))
                for i, (n, u) in enumerate(zip(JOINT_NAMES, URDF_JOINT_NAMES))]
