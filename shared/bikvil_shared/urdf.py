"""A URDF's kinematic tree and forward kinematics, without a robotics library (pure numpy + xml).

Used by the live views (web console, Foxglove bridge) to place each link of the robot from the controller's
joint state: for a joint j from link ``parent`` to link ``child``

    T_parent→child(q) = T_origin · M(q),   M = Rot(axis, q) (revolute/continuous) or Trans(axis·q) (prismatic)

with T_origin from ``<origin xyz rpy>`` (rpy: fixed-axis roll, pitch, yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll)).
Link poses are in the frame of the root link (for ARMAR-6 the robot base frame: x forward, y left, z up).

``armar_joint(name)`` maps the controller's joint names (``torso``, ``left_Cla1`` … ``right_Wri2``) to the ARMAR-6
URDF's (``torso_joint``, ``arm_t12_joint_r0`` … ``arm_t8_joint_r1``).
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_ARM = {"Cla1": "arm_t12", "Sho1": "arm_t23", "Sho2": "arm_t34", "Sho3": "arm_t45", "Elb1": "arm_t56",
        "Elb2": "arm_t67", "Wri1": "arm_t78", "Wri2": "arm_t8"}
_SIDE = {"left": "r0", "right": "r1"}


class URDFError(ValueError):
    """A URDF that cannot be read (names the element)."""


@dataclass
class Visual:
    """A mesh of a link: ``mesh`` (the URDF's filename URI), ``origin`` 4×4 link → mesh, ``scale``."""

    mesh: str
    origin: np.ndarray
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray


@dataclass
class Robot:
    """The tree of a URDF: ``root`` link, joints in parent-before-child order, visuals and collisions per link."""

    name: str
    root: str
    joints: list[Joint]
    visuals: dict[str, list[Visual]] = field(default_factory=dict)
    collisions: dict[str, list[Visual]] = field(default_factory=dict)

    @property
    def links(self) -> list[str]:
        return [self.root] + [j.child for j in self.joints]

    def link_poses(self, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Every link's pose (4×4, root frame) for joint values ``q`` (URDF joint name → rad or m; others 0)."""
        q = q or {}
        out = {self.root: np.eye(4)}
        for j in self.joints:
            out[j.child] = out[j.parent] @ self.joint_transform(j, float(q.get(j.name, 0.0)))
        return out

    @staticmethod
    def joint_transform(j: Joint, value: float) -> np.ndarray:
        """T_parent→child of joint ``j`` at ``value`` (non-finite values count as 0)."""
        if not np.isfinite(value):
            value = 0.0
        m = np.eye(4)
        if j.type in ("revolute", "continuous"):
            m[:3, :3] = axis_angle(j.axis, value)
        elif j.type == "prismatic":
            m[:3, 3] = j.axis * value
        return j.origin @ m


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: R = I + sin θ [a]× + (1 − cos θ) [a]×²."""
    a = np.asarray(axis, float) / (np.linalg.norm(axis) or 1.0)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _floats(text: str | None, n: int, where: str) -> list[float]:
    if text is None:
        return [0.0] * n
    parts = [p for p in re.split(r"[\s,]+", text.strip()) if p]   # the armar URDF has a stray comma
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise URDFError(f"{where}: {text!r} is not {n} numbers") from None
    if len(vals) != n or not all(np.isfinite(vals)):
        raise URDFError(f"{where}: {text!r} is not {n} finite numbers")
    return vals


def _origin(el: ET.Element | None, where: str) -> np.ndarray:
    T = np.eye(4)
    if el is not None:
        T[:3, :3] = rpy_matrix(*_floats(el.get("rpy"), 3, f"{where} rpy"))
        T[:3, 3] = _floats(el.get("xyz"), 3, f"{where} xyz")
    return T


def parse(text: str) -> Robot:
    """The kinematic tree of URDF ``text``; URDFError names a malformed element."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise URDFError(f"not valid XML: {e}") from None
    if root.tag != "robot":
        raise URDFError(f"the root element is <{root.tag}>, not <robot>")
    visuals: dict[str, list[Visual]] = {}
    collisions: dict[str, list[Visual]] = {}
    for link in root.findall("link"):
        name = link.get("name", "")
        for tag, into in (("visual", visuals), ("collision", collisions)):
            for v in link.findall(tag):
                mesh = v.find("geometry/mesh")
                if mesh is not None and mesh.get("filename"):
                    scale = tuple(_floats(mesh.get("scale"), 3, f"link {name} mesh scale")) if mesh.get("scale") \
                        else (1.0, 1.0, 1.0)
                    into.setdefault(name, []).append(Visual(mesh.get("filename"), _origin(v.find("origin"),
                                                            f"link {name} {tag}"), scale))
    joints = []
    for j in root.findall("joint"):
        name = j.get("name", "")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise URDFError(f"joint {name!r} lacks <parent> or <child>")
        axis = np.array(_floats(j.find("axis").get("xyz") if j.find("axis") is not None else "1 0 0", 3,
                                f"joint {name} axis"))
        joints.append(Joint(name, j.get("type", "fixed"), parent.get("link", ""), child.get("link", ""),
                            _origin(j.find("origin"), f"joint {name} origin"), axis))
    children = {j.child for j in joints}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise URDFError(f"the URDF must have one root link, has {roots}")
    ordered, known, todo = [], {roots[0]}, list(joints)
    while todo:
        ready = [j for j in todo if j.parent in known]
        if not ready:
            raise URDFError(f"joints {[j.name for j in todo]} hang from unknown links")
        for j in ready:
            ordered.append(j)
            known.add(j.child)
            todo.remove(j)
    return Robot(root.get("name", "robot"), roots[0], ordered, visuals, collisions)


def clean_text(text: str) -> str:
    """The URDF with stray commas in ``xyz``/``rpy`` attributes removed (other readers reject them)."""
    def fix(m: re.Match) -> str:
        return m.group(1) + '="' + " ".join(p for p in re.split(r"[\s,]+", m.group(2)) if p) + '"'
    return re.sub(r'\b(xyz|rpy)="([^"]*)"', fix, text)


def armar_urdf_path(name: str = "armar6") -> Path:
    """The URDF of the PyPI package ``armar`` (the controller's robot)."""
    from armar.urdf_provider import get_path_to_urdf_file

    return Path(get_path_to_urdf_file(name))


def armar_package_root() -> Path:
    """The directory that ``package://armar/`` URIs of the URDF refer to."""
    return armar_urdf_path().parents[2]


def armar_joint(name: str) -> str:
    """Controller joint name → ARMAR-6 URDF joint name (``left_Sho2`` → ``arm_t34_joint_r0``)."""
    if name == "torso":
        return "torso_joint"
    side, _, j = name.partition("_")
    if side not in _SIDE or j not in _ARM:
        raise ValueError(f"{name!r} is not a controller joint name (torso, left_/right_ Cla1…Wri2)")
    return f"{_ARM[j]}_joint_{_SIDE[side]}"


def armar_q(joint_names: list[str], q: list[float]) -> dict[str, float]:
    """The controller's joint vector as URDF joint values (unknown names and non-finite values skipped)."""
    out = {}
    for n, v in zip(joint_names, q):
        try:
            if np.isfinite(v):
                out[armar_joint(n)] = float(v)
        except (ValueError, TypeError):
            continue
    return out
