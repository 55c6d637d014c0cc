"""A scene snapshot (one RGB-D view of a new scene and the camera's pose in the robot base frame) → the
:class:`bikvil_proto.perception.SceneRequest` that scene perception answers (ingest's ``POST /v1/scenes`` and
``bikvil control scene --snapshot`` both read snapshots here).

Two forms: a one-frame demo bundle (docs/bundle.md; only its first frame is used; its ``camera.json`` adds
``base_from_camera``), or a colour image, a 16-bit depth PNG and ``camera.json`` given apart. ``camera.json``:
the bundle's intrinsics keys plus ``base_from_camera``, 16 finite numbers, row-major, camera (OpenCV axes) →
robot base, metres. Every problem raises :class:`SnapshotError` saying what is wrong and where.
"""
from __future__ import annotations

import json
import math

import cv2
import numpy as np

from bikvil_proto.perception import CameraInfo, FrameBatch, SceneRequest

from .bundle import BundleError, open_bundle
from .topics import check_name


class SnapshotError(ValueError):
    """A snapshot that cannot be used; ``where`` names the part (``depth``, ``camera.json``, ``file`` ...)."""

    def __init__(self, message: str, where: str):
        super().__init__(message)
        self.where = where


def base_from_camera(cam: dict, where: str = "camera.json") -> list[float]:
    """The 16 numbers of ``cam["base_from_camera"]``, checked to be a rigid transform."""
    v = cam.get("base_from_camera")
    if not isinstance(v, list) or len(v) != 16 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                          and math.isfinite(x) for x in v):
        raise SnapshotError(f"{where}: key 'base_from_camera' must be 16 finite numbers (the camera's pose in the "
                            "robot base frame, row-major 4×4)", where)
    T = np.asarray(v, float).reshape(4, 4)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise SnapshotError(f"{where}: 'base_from_camera' is not a rigid transform (rotation orthonormal, last row "
                            "0 0 0 1)", where)
    return [float(x) for x in v]


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV cannot fail on a valid array
        raise SnapshotError("could not encode the image", "file")
    return buf.tobytes()


def _request(task: str, rgb: np.ndarray, depth_m: np.ndarray, cam: CameraInfo, pose: list[float]) -> SceneRequest:
    d = np.nan_to_num(depth_m, nan=0.0) / cam.depth_scale
    if not np.any(d > 0):
        raise SnapshotError("the snapshot's depth is empty (no pixel > 0): scene perception needs depth", "depth")
    frame = FrameBatch(task=task, demo="snapshot", first=0, total=1, fps=1.0, camera=cam, objects=["scene"],
                       rgb=[_png(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))],
                       depth=[_png(np.clip(np.round(d), 0, 65535).astype(np.uint16))])
    return SceneRequest(task=task, frame=frame, base_from_camera=pose)


def from_bundle(task: str, data: bytes | str) -> SceneRequest:
    """A SceneRequest from a one-frame bundle (zip bytes or a path)."""
    check_task(task)
    try:
        with open_bundle(data) as b:
            if b.depth is None:
                raise SnapshotError(f"{b.label}: the snapshot has no depth (stereo bundles are not taken; give "
                                    "depth/000000.png)", "depth")
            cam_json = json.loads(b.store.read("camera.json").decode("utf-8"))
            _, rgb, depth, _ = next(b.frames(0, 1))
            c = b.camera
            cam = CameraInfo(width=c.width, height=c.height, fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy,
                             depth_scale=c.depth_scale)
    except BundleError as e:
        msg = str(e)
        raise SnapshotError(msg, "depth" if ": depth" in msg else "file") from None
    return _request(task, rgb, depth, cam, base_from_camera(cam_json))


def from_images(task: str, rgb: bytes, depth: bytes | None, camera: bytes) -> SceneRequest:
    """A SceneRequest from a colour image (PNG/JPEG), a 16-bit depth PNG and camera.json (bytes each)."""
    check_task(task)
    try:
        cam_json = json.loads(camera.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SnapshotError(f"camera.json: not JSON ({e})", "camera") from None
    if not isinstance(cam_json, dict):
        raise SnapshotError("camera.json: must hold a JSON object", "camera")
    try:
        cam = CameraInfo(**{k: cam_json[k] for k in ("width", "height", "fx", "fy", "cx", "cy")},
                         depth_scale=cam_json.get("depth_scale", 0.001))
    except (KeyError, TypeError) as e:
        raise SnapshotError(f"camera.json: missing or bad intrinsics ({e}); needs fx, fy, cx, cy, width, height",
                            "camera") from None
    pose = base_from_camera(cam_json)
    if not depth:
        raise SnapshotError("the snapshot has no depth: give a 16-bit depth PNG as 'depth'", "depth")
    bgr = cv2.imdecode(np.frombuffer(rgb, np.uint8), cv2.IMREAD_COLOR) if rgb else None
    if bgr is None:
        raise SnapshotError("'rgb' is not a decodable PNG/JPEG image", "rgb")
    d = cv2.imdecode(np.frombuffer(depth, np.uint8), cv2.IMREAD_UNCHANGED)
    if d is None or d.ndim != 2 or d.dtype != np.uint16:
        raise SnapshotError("'depth' must be a 16-bit single-channel PNG (depth units × depth_scale = metres)",
                            "depth")
    for name, img in (("rgb", bgr), ("depth", d)):
        if img.shape[:2] != (cam.height, cam.width):
            raise SnapshotError(f"'{name}' is {img.shape[1]}×{img.shape[0]}, camera.json says "
                                f"{cam.width}×{cam.height}", name)
    return _request(task, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), d.astype(np.float32) * cam.depth_scale, cam, pose)


def check_task(task: str) -> str:
    try:
        return check_name("task", task)
    except ValueError as e:
        raise SnapshotError(str(e), "task") from None
