"""The scripting kit shared by the task families: poses, smooth moves, grasp schedules, camera, build.

A script places object instances on the table (world frame: z up, table top z = 0, the person sits at −y
looking towards +y, their right hand at +x), schedules object moves (minimum-jerk timing along a smooth path
through via points, rotations slerped) and grasps (hand, object, frames, wrist pose in the object frame).
:meth:`Script.build` turns that into a :class:`~bikvil_synth.scene.SynthDemo`: objects not in a move stay
put; a hand approaches its object (open, closing just before contact), moves rigidly with it while
grasped, then opens and retreats to rest.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from bikvil_shared.camera import look_at  # noqa: F401 - the one look_at (snapshot imports it from here)
from bikvil_shared.geometry import rotation_about
from bikvil_shared.objects import ObjectInstance, make_instance
from bikvil_shared.objects.surfaces import catmull_rom

from .. import hands as H
from ..scene import Camera, SynthDemo


@dataclass(frozen=True)
class WorldSettings:
    """The fixed facts of the synthetic world (camera, rest poses, timing); defaults mimic a head camera."""

    fps: float = 15.0                      #: frames per second of every demo
    width: int = 640                       #: image width, pixels
    height: int = 480                      #: image height, pixels
    focal: float = 610.0                   #: focal length, pixels (≈ 55° horizontal field of view)
    cam_pos_lo: tuple = (-0.08, -0.78, 0.55)   #: camera position box, lower corner (m, world)
    cam_pos_hi: tuple = (0.08, -0.68, 0.65)    #: camera position box, upper corner
    cam_target_lo: tuple = (-0.04, -0.06, 0.0)  #: look-at point box, lower corner
    cam_target_hi: tuple = (0.04, 0.0, 0.0)     #: look-at point box, upper corner
    rest_left: tuple = (-0.22, -0.40, 0.07)    #: left wrist at rest (m)
    rest_right: tuple = (0.22, -0.40, 0.07)    #: right wrist at rest (m)
    approach_s: float = 0.6                #: shortest hand reach (approach or retreat), seconds
    reach_max_s: float = 2.0               #: longest hand reach, seconds
    reach_speed: float = 0.4              #: mean wrist speed of a reach (m/s); peak ≈ 1.9 × this
    open_closure: float = 0.1              #: finger closure of a free hand (0 open, 1 fist)
    pregrasp_lift: float = 0.05            #: the approach comes down from this height above the grasp (m)


SETTINGS = WorldSettings()


def pose(xyz, yaw: float = 0.0, R: np.ndarray | None = None) -> np.ndarray:
    """A 4×4 pose at ``xyz`` rotated by ``R`` (default: ``yaw`` radians about z)."""
    T = np.eye(4)
    T[:3, :3] = rotation_about([0, 0, 1], yaw) if R is None else R
    T[:3, 3] = xyz
    return T


def yaw_of(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s ** 2)


def random_camera(rng: np.random.Generator, s: WorldSettings = SETTINGS) -> Camera:
    """A head-camera viewpoint behind the person's hands, looking down at the table."""
    pos = rng.uniform(s.cam_pos_lo, s.cam_pos_hi)
    tgt = rng.uniform(s.cam_target_lo, s.cam_target_hi)
    K = np.array([[s.focal, 0, s.width / 2], [0, s.focal, s.height / 2], [0, 0, 1.0]])
    return Camera(width=s.width, height=s.height, K=K, world_to_cam=look_at(pos, tgt))


@dataclass
class Grasp:
    """A grasp: ``hand`` holds ``obj`` from frame f0 to f1 (exclusive) with the wrist at ``T_obj_wrist``."""

    hand: str
    obj: str
    f0: int
    f1: int
    T_obj_wrist: np.ndarray
    closure: float = 0.8


@dataclass
class _Move:
    f0: int
    f1: int
    poses: list[np.ndarray]  # start, via..., end


@dataclass
class Script:
    """One demo being scripted; see the module docstring."""

    task: str
    style: str
    demo: str
    rng: np.random.Generator
    duration: float
    settings: WorldSettings = SETTINGS
    objects: dict[str, ObjectInstance] = field(default_factory=dict)
    start: dict[str, np.ndarray] = field(default_factory=dict)
    moves: dict[str, list[_Move]] = field(default_factory=dict)
    grasps: list[Grasp] = field(default_factory=list)
    truth: dict = field(default_factory=dict)
    hand_shape: H.HandShape = H.HandShape()
    index: int = 0                          #: the demo's number in its set (drives :meth:`spread`)

    def __post_init__(self) -> None:
        self.T = int(round(self.duration * self.settings.fps))
        self.hand_shape = H.HandShape(scale=float(self.rng.uniform(0.93, 1.07)))

    def spread(self, k: int = 1) -> float:
        """A fraction in [0, 1) well spread over the demos of a set: frac(index · α_k), α_k irrational.

        Random draws of 6 demos often bunch up; these low-discrepancy sequences make the variations the
        paper's constraints depend on (e.g. a yaw about a p2p point) cover their range for any demo count.
        Different k give independent sequences (α = φ⁻¹, √2 − 1, √3 − 1, √5 − 2), so their differences spread too.
        """
        alpha = (0.6180339887498949, 0.4142135623730951, 0.7320508075688772, 0.2360679774997898)[(k - 1) % 4]
        return float((self.index * alpha) % 1.0)

    def frame(self, seconds: float) -> int:
        """Frame index of a time in seconds."""
        return max(0, int(round(seconds * self.settings.fps)))

    def finish(self, seconds: float) -> "Script":
        """Fix the demo length (set after the schedule is known)."""
        self.duration = float(seconds)
        self.T = int(round(self.duration * self.settings.fps))
        return self

    def add(self, category: str, name: str, T0: np.ndarray) -> ObjectInstance:
        inst = make_instance(category, self.rng, name)
        self.objects[name] = inst
        self.start[name] = np.asarray(T0, float)
        self.moves[name] = []
        return inst

    def pose_at(self, name: str, f: int) -> np.ndarray:
        """The object's pose at frame f given the moves scheduled so far."""
        P = self.start[name]
        for m in self.moves[name]:
            if f >= m.f1:
                P = m.poses[-1]
            elif f > m.f0:
                return _interp(m, np.array([f]))[0]
        return P

    def move(self, name: str, f0: int, f1: int, end: np.ndarray, via: list[np.ndarray] = ()) -> None:
        """Move ``name`` from its pose at f0 to ``end`` at f1 through ``via`` poses (minimum-jerk)."""
        if f1 <= f0:
            raise ValueError(f"{self.task}: move of {name} must end after it starts ({f0} -> {f1})")
        self.moves[name].append(_Move(f0, f1, [self.pose_at(name, f0), *via, np.asarray(end, float)]))

    def grasp(self, hand: str, obj: str, f0: int, f1: int, point, fingers, palm_normal, closure=0.8) -> Grasp:
        """Hold ``obj`` with ``hand`` over [f0, f1): the grasp point and directions are in the object frame."""
        R = H.hand_frame(np.asarray(fingers, float), np.asarray(palm_normal, float))
        g = Grasp(hand, obj, f0, f1, H.wrist_for_grasp(hand, R, point, self.hand_shape, closure), closure)
        self.grasps.append(g)
        return g

    # -------------------------------------------------------------- build
    def object_poses(self) -> dict[str, np.ndarray]:
        out = {}
        for name in self.objects:
            P = np.repeat(self.start[name][None], self.T, axis=0)
            for m in self.moves[name]:
                f = np.arange(m.f0, self.T)
                P[m.f0:] = _interp(m, f)
            out[name] = P
        return out

    #: keys of ``truth`` that hold frame indices (shifted with the schedule)
    FRAME_KEYS = ("pour_start", "both_hold")

    def _lead_in(self) -> None:
        """Prepend idle frames when a first reach from rest would have to be faster than the settings allow."""
        poses = self.object_poses()
        lead = 0
        for hand in H.HANDS:
            mine = sorted((g for g in self.grasps if g.hand == hand), key=lambda g: g.f0)
            if mine and mine[0].f0 > 0:
                g = mine[0]
                need = self._reach_frames(self._rest(hand), poses[g.obj][g.f0] @ g.T_obj_wrist)
                lead = max(lead, need - g.f0)
        if lead <= 0:
            return
        for ms in self.moves.values():
            for m in ms:
                m.f0, m.f1 = m.f0 + lead, m.f1 + lead
        for g in self.grasps:
            g.f0, g.f1 = (g.f0 + lead if g.f0 > 0 else 0), g.f1 + lead
        for k in self.FRAME_KEYS:
            if k in self.truth:
                v = self.truth[k]
                self.truth[k] = [x + lead for x in v] if isinstance(v, list) else v + lead
        self.T += lead
        self.duration = self.T / self.settings.fps

    def build(self, camera: Camera | None = None) -> SynthDemo:
        self._lead_in()
        poses = self.object_poses()
        hands, gr = {}, {}
        for hand in H.HANDS:
            mine = sorted((g for g in self.grasps if g.hand == hand), key=lambda g: g.f0)
            if not mine:
                continue
            hands[hand] = self._hand_track(hand, mine, poses)
            gr[hand] = [(g.f0, g.f1, g.obj) for g in mine]
        cam = camera or random_camera(self.rng, self.settings)
        return SynthDemo(task=self.task, style=self.style, demo=self.demo, fps=self.settings.fps,
                         objects=left_to_right(list(self.objects.values()), poses, cam), poses=poses, hands=hands,
                         camera=cam,
                         segment=(0, self.T), grasps=gr, truth=self.truth)

    def _rest(self, hand: str) -> np.ndarray:
        s = self.settings
        left = hand == "left_hand"
        xyz = np.array(s.rest_left if left else s.rest_right)
        fingers = np.array([0.35 if left else -0.35, 1.0, -0.15])
        return _wrist(H.hand_frame(fingers, [0, 0, -1.0]), xyz)

    def _reach_frames(self, a: np.ndarray, b: np.ndarray) -> int:
        """Frames a reach from wrist pose a to b takes (distance / reach speed, within the settings' bounds)."""
        s = self.settings
        d = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
        return self.frame(float(np.clip(d / s.reach_speed, s.approach_s, s.reach_max_s)))

    def _hand_track(self, hand: str, grasps: list[Grasp], poses: dict) -> np.ndarray:
        s = self.settings
        T = self.T
        W = np.repeat(self._rest(hand)[None], T, axis=0)
        closure = np.full(T, s.open_closure)
        prev_end = 0
        for k, g in enumerate(grasps):
            held = poses[g.obj][g.f0:g.f1] @ g.T_obj_wrist
            W[g.f0:g.f1] = held
            closure[g.f0:g.f1] = g.closure
            # approach: from where the hand is (rest or after the previous retreat) down onto the grasp
            target = poses[g.obj][g.f0] @ g.T_obj_wrist
            a0 = max(prev_end, g.f0 - self._reach_frames(W[prev_end], target))
            if g.f0 > a0:
                pre = target.copy()
                pre[:3, 3] += np.array([0, 0, s.pregrasp_lift]) - 0.03 * target[:3, 0]
                f = np.arange(a0, g.f0)
                W[a0:g.f0] = _path([W[a0], pre, target], (f - a0) / (g.f0 - a0))
                ramp = np.clip(((f - a0) / (g.f0 - a0) - 0.6) / 0.4, 0, 1)
                closure[a0:g.f0] = s.open_closure + ramp * (g.closure - s.open_closure)
            # retreat: open, lift, back to rest (or to the next approach start)
            if g.f1 < T:
                last = W[g.f1 - 1]
                nR = self._reach_frames(last, self._rest(hand))
                nxt = grasps[k + 1].f0 - nR if k + 1 < len(grasps) else 10 ** 9
                n = max(1, min(nR, nxt - g.f1))   # the reach's length (it may run past the demo's end)
                r1 = min(T, g.f1 + n)
                up = last.copy()
                up[:3, 3] += np.array([0, 0, s.pregrasp_lift]) - 0.04 * last[:3, 0]
                f = np.arange(g.f1, r1)
                W[g.f1:r1] = _path([last, up, self._rest(hand)], (f - g.f1 + 1) / n)
                closure[g.f1:r1] = g.closure + np.clip((f - g.f1 + 1) / max(1, 0.3 * n), 0, 1) * (
                    s.open_closure - g.closure)
                W[r1:] = W[r1 - 1]
                closure[r1:] = s.open_closure
                prev_end = r1
        return np.stack([H.place(hand, W[t], closure[t], self.hand_shape) for t in range(T)])


def _wrist(R: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, xyz
    return T


def _path(poses: list[np.ndarray], s: np.ndarray) -> np.ndarray:
    """Poses along a smooth path through ``poses`` at phase s ∈ [0, 1].

    Minimum-jerk timing over the whole path, with the knots spaced by chord length (plus a little for the
    rotation), so the speed does not jump between a long and a short segment.
    """
    s = min_jerk(np.asarray(s, float))
    xyz = np.stack([p[:3, 3] for p in poses])
    rots = Rotation.from_matrix(np.stack([p[:3, :3] for p in poses]))
    seg = np.linalg.norm(np.diff(xyz, axis=0), axis=1) + 0.05 * (rots[1:] * rots[:-1].inv()).magnitude() + 1e-9
    knots = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
    u = np.interp(s, knots, np.linspace(0, 1, len(poses)))  # chord-length phase → uniform spline parameter
    pos = catmull_rom(xyz, u)
    rot = Slerp(knots, rots)(s).as_matrix()
    out = np.repeat(np.eye(4)[None], len(s), axis=0)
    out[:, :3, :3], out[:, :3, 3] = rot, pos
    return out


def _interp(m: _Move, f: np.ndarray) -> np.ndarray:
    return _path(m.poses, (f - m.f0) / (m.f1 - m.f0))


def jitter(rng: np.random.Generator, scale: float = 0.12) -> float:
    """A random timing factor around 1 (± ``scale``)."""
    return float(rng.uniform(1 - scale, 1 + scale))


FLAT_M = 0.005   #: an object whose points span less than this in height (world z) lies flat on the table (a mat)


def left_to_right(objects: list, poses: dict, camera: Camera) -> list:
    """The objects as a bundle lists them (docs/bundle.md): left to right in the first frame's image (by the image
    column x/z of each object's point centroid in the camera frame), flat objects after the others, the order
    tracking names its frame-0 clusters by."""
    wc = np.asarray(camera.world_to_cam, float)

    def key(o) -> tuple[bool, float]:
        W = np.asarray(poses[o.name][0], float)
        pts = np.asarray(o.points, float) @ W[:3, :3].T + W[:3, 3]
        c = pts.mean(axis=0) @ wc[:3, :3].T + wc[:3, 3]
        return bool(np.ptp(pts[:, 2]) < FLAT_M), float(c[0] / c[2])
    return sorted(objects, key=key)
