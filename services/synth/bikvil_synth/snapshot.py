"""One RGB-D snapshot of a new scene, seen from ARMAR-6's head camera (what the robot sees before it acts).

Frames: the synthetic world (z up, table top z = 0) and the robot base, related by
:data:`bikvil_proto.controller.DEFAULT_BASE_FROM_WORLD` (the robot stands where the demonstrator sat). The head
camera sits at ``eye`` in the base frame and looks at ``target`` (no roll; OpenCV axes), so its pose in the
base frame, ``base_from_camera``, is what the robot's kinematics would give; it travels with the snapshot.

Options a perception test needs: a right hand hovering over one object (occluding part of it, not touching),
an extra object (a second instance of a category already in the scene, or any instance), and objects left out.
``write_snapshot`` writes a one-frame demo bundle (docs/bundle.md) whose ``camera.json`` adds
``base_from_camera`` (16 numbers, row-major), plus ``<name>.truth.npz`` with the true poses (for judging only).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bikvil_proto.controller import DEFAULT_BASE_FROM_WORLD

from . import hands as H
from .render import RenderSettings, render_demo, scaled_K
from .scene import Camera, SynthDemo
from .tasks.base import look_at


@dataclass(frozen=True)
class HeadCamera:
    """ARMAR-6's head camera (Roboception-like RGB-D): where it is in the robot base frame and its optics."""

    eye: tuple = (0.05, 0.0, 1.62)       #: camera centre in the base frame (m): head height of a 1.92 m robot
    target: tuple = (0.49, 0.0, 0.80)    #: look-at point in the base frame (m): the table top in front (pitch ≈ 62°),
                                         #: so the whole workspace of the task styles is in view
    focal: float = 520.0                 #: focal length at 640 px width (≈ 63° × 50° field of view)
    width: int = 640
    height: int = 480


HEAD = HeadCamera()


def base_from_world() -> np.ndarray:
    """(4, 4) world → robot base."""
    return np.asarray(DEFAULT_BASE_FROM_WORLD, float).reshape(4, 4)


def head_camera(cam: HeadCamera = HEAD, width: int | None = None, height: int | None = None
                ) -> tuple[Camera, np.ndarray]:
    """(the synthetic Camera of the head, base_from_camera (4, 4))."""
    W, Hh = width or cam.width, height or cam.height
    f = cam.focal * W / 640.0
    K = np.array([[f, 0, W / 2], [0, f, Hh / 2], [0, 0, 1.0]])
    world_from_base = np.linalg.inv(base_from_world())
    eye = world_from_base[:3, :3] @ np.asarray(cam.eye, float) + world_from_base[:3, 3]
    tgt = world_from_base[:3, :3] @ np.asarray(cam.target, float) + world_from_base[:3, 3]
    w2c = look_at(eye, tgt)
    return Camera(width=W, height=Hh, K=K, world_to_cam=w2c), base_from_world() @ np.linalg.inv(w2c)


@dataclass
class Snapshot:
    """One rendered view: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 m (NaN unknown), ``K``,
    ``base_from_camera`` (4, 4); ground truth for judging: ``objects`` (the instances in view), ``poses``
    (name → object→world (4, 4)), ``mask`` (object ids, objects[i-1]) and ``hand_mask``."""

    task: str
    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    base_from_camera: np.ndarray
    objects: list
    poses: dict[str, np.ndarray]
    mask: np.ndarray
    hand_mask: np.ndarray
    meta: dict = field(default_factory=dict)


def hover_hand(target_world: np.ndarray, height: float = 0.07, back: float = 0.10, side: str = "right_hand",
               yaw: float = np.pi / 2) -> np.ndarray:
    """Joints (21, 3) of an open hand, palm down, ``height`` m above ``target_world``, fingers along ``yaw``
    (world, rad; π/2 = away from the robot), the middle of the palm ``back`` m before the target (so the
    fingers, not the whole hand, reach over it)."""
    d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    R = H.hand_frame(d, [0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(target_world, float) + np.array([0, 0, height]) - back * d - R @ np.array([0.06, 0, 0])
    return H.place(side, T, 0.1)


def render_snapshot(sd: SynthDemo, t: int = 0, cam: HeadCamera = HEAD, width: int | None = None,
                    height: int | None = None, hand_over: str | None = None, hand_height: float = 0.07,
                    hand_back: float | None = None,
                    drop: tuple[str, ...] = (), extra: tuple = (),
                    settings: RenderSettings = RenderSettings()) -> Snapshot:
    """Frame ``t`` of ``sd``'s objects seen by the head camera. ``hand_over``: an object a right hand hovers
    over (``hand_height`` m above its top, palm ``hand_back`` m before its centre; default: half its
    largest width + 4 cm, so the fingers cover its near part); ``drop``: objects left out; ``extra``: (ObjectInstance, pose 4×4
    object→world) added to the view. No hand of the demo is drawn."""
    camera, b_c = head_camera(cam, width, height)
    objs = [o for o in sd.objects if o.name not in drop] + [o for o, _ in extra]
    poses = {o.name: np.asarray(sd.poses[o.name][t], float) for o in sd.objects if o.name not in drop}
    poses.update({o.name: np.asarray(T, float) for o, T in extra})
    hands: dict[str, np.ndarray] = {}
    if hand_over is not None:
        o = next(x for x in objs if x.name == hand_over)
        P = poses[hand_over]
        top = P[:3, :3] @ o.vertices.T
        c = P[:3, 3] + np.r_[top[:2].mean(axis=1), top[2].max()]
        back = hand_back if hand_back is not None else 0.5 * float(np.ptp(top[:2], axis=1).max()) + 0.04
        hands["right_hand"] = hover_hand(c, hand_height, back)[None]
    one = replace(sd, objects=objs, poses={n: P[None] for n, P in poses.items()}, hands=hands, camera=camera,
                  segment=(0, 1), grasps={})
    fr = next(iter(render_demo(one, camera.width, camera.height, settings, with_flow=False)))
    return Snapshot(task=sd.task, rgb=fr.rgb, depth=fr.depth, K=scaled_K(camera, camera.width, camera.height),
                    base_from_camera=b_c, objects=objs, poses=poses, mask=fr.mask, hand_mask=fr.hand_mask,
                    meta={"demo": sd.demo, "hand_over": hand_over, "dropped": list(drop),
                          "extra": [o.name for o, _ in extra]})


def camera_json(snap: Snapshot) -> dict:
    """camera.json of a snapshot: intrinsics, depth scale and the camera's pose in the robot base frame."""
    K = snap.K
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
            "width": int(snap.rgb.shape[1]), "height": int(snap.rgb.shape[0]), "depth_scale": 0.001,
            "base_from_camera": [float(x) for x in snap.base_from_camera.ravel()]}


def write_snapshot(snap: Snapshot, out: Path, name: str = "snapshot", with_depth: bool = True) -> Path:
    """``out/<name>.zip``: a one-frame bundle (PNG rgb and 16-bit depth; no masks) and ``out/<name>.truth.npz``
    (``poses/<object>`` object→world, ``base_from_world``; judging only). ``with_depth=False`` leaves the depth
    out (to test refusals)."""
    from bikvil_shared.bundle_write import BundleWriter

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"task": snap.task, "demo": name, "fps": 1.0, "objects": [], "snapshot": True}
    w = BundleWriter(out / name, meta, camera_json(snap), fmt="zip", rgb_video=False, depth_video=False)
    w.add(snap.rgb, snap.depth, None)
    path = Path(w.close())
    if not with_depth:
        import zipfile
        tmp = path.with_suffix(".tmp")
        with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp, "w") as zout:
            for item in zin.infolist():
                if "depth" not in item.filename:
                    zout.writestr(item, zin.read(item.filename))
        tmp.replace(path)
    np.savez(out / f"{name}.truth.npz", base_from_world=base_from_world(),
             **{f"poses/{n}": T for n, T in snap.poses.items()}, meta=np.array(json.dumps(snap.meta)))
    return path


def first_frame_points(sd: SynthDemo, width: int = 640, height: int = 480, tol: float = 0.004
                       ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Ground truth of frame 0 of a demo, for references built from ground truth (benchmarks, tests): object →
    (its candidate points (P, 3) in the demo's camera frame, (P,) bool seen in frame 0 (depth there within
    ``tol`` m), the table normal (3,) in the camera frame, towards the camera)."""
    from .render import transform

    K = scaled_K(sd.camera, width, height)
    fr = next(iter(render_demo(replace(sd, poses={n: P[:1] for n, P in sd.poses.items()},
                                       hands={h: j[:1] for h, j in sd.hands.items()}), width, height,
                               with_flow=False)))
    wc = np.asarray(sd.camera.world_to_cam, float)
    up = wc[:3, :3] @ np.array([0.0, 0.0, 1.0])
    out = {}
    for o in sd.objects:
        X = transform(wc @ sd.poses[o.name][0], np.asarray(o.points, float))
        u = np.round(K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]).astype(int)
        v = np.round(K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]).astype(int)
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        seen = np.zeros(len(X), bool)
        z = fr.depth[np.clip(v, 0, height - 1), np.clip(u, 0, width - 1)]
        seen[inside] = np.abs(z[inside] - X[inside, 2]) < tol
        out[o.name] = (X, seen, up)
    return out
