"""Intel RealSense recordings (realsense-viewer / librealsense ``.bag``: ROS 1 bags in librealsense's layout), read
with rosbags — no librealsense, no device, no real-time playback.

Topics used (N, M = sensor indices):

| topic | message | what |
|---|---|---|
| ``/device_0/sensor_N/Depth_0/image/data`` | sensor_msgs/Image (mono16 / 16UC1) | depth in units of the depth scale |
| ``/device_0/sensor_M/Color_0/image/data`` | sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8) | colour |
| ``.../Depth_0/info/camera_info``, ``.../Color_0/info/camera_info`` | sensor_msgs/CameraInfo | intrinsics (K, D) |
| ``/device_0/sensor_N/option/Depth Units/value`` | std_msgs/Float32 | depth scale (metres per unit) |
| ``.../Depth_0/tf/0``, ``.../Color_0/tf/0`` | geometry_msgs/Transform | stream → reference: p_ref = R(q) p + t (m) |

Depth is registered into the colour camera with x_colour = R_cᵀ (R_d x_depth + t_d − t_c) (both streams' poses
relative to the same reference stream); a stream without a ``tf`` topic is the reference (identity).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .common import Budget, Calibration, RecordingError, Source
from .rosbag import _events, camera_from_info, closed_on_error, open_reader

STREAM = re.compile(r"^/device_\d+/sensor_(\d+)/(Depth|Color)_(\d+)/image/data$")


def is_realsense(topics: set[str]) -> bool:
    return any(STREAM.match(t) for t in topics)


def quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of the unit quaternion (x, y, z, w)."""
    q = np.array([w, x, y, z], float)
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise ValueError("zero quaternion")
    w, x, y, z = q / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_realsense(path: Path, budget: Budget, where: str) -> Source:
    """Open a RealSense .bag: both cameras, depth scale and extrinsics from the info topics, then image events."""
    r = open_reader(path, where)
    with closed_on_error(r, where, "RealSense bag"):
        topics = {c.topic for c in r.connections}
        streams = {m.group(2): t for t in sorted(topics) if (m := STREAM.match(t))}
        if "Depth" not in streams:
            raise RecordingError(f"{where}: no depth stream (no /device_0/sensor_*/Depth_0/image/data topic)")
        if "Color" not in streams:
            raise RecordingError(f"{where}: no colour stream (no /device_0/sensor_*/Color_0/image/data topic)")
        base = {k: t[: -len("/image/data")] for k, t in streams.items()}
        sensor = STREAM.match(streams["Depth"]).group(1)
        dev = streams["Depth"].split("/")[1]
        want = {f"{base['Depth']}/info/camera_info": "depth_info", f"{base['Color']}/info/camera_info": "color_info",
                f"/{dev}/sensor_{sensor}/option/Depth Units/value": "scale",
                f"{base['Depth']}/tf/0": "depth_tf", f"{base['Color']}/tf/0": "color_tf"}
        got: dict = {}
        for conn, _ts, raw in r.messages(connections=[c for c in r.connections if c.topic in want]):
            key = want[conn.topic]
            if key not in got:
                got[key] = r.deserialize(raw, conn.msgtype)
            if len(got) == len(want):
                break
        for key, what in (("depth_info", "depth camera_info"), ("color_info", "colour camera_info")):
            if key not in got:
                topic = next(t for t, k in want.items() if k == key)
                raise RecordingError(f"{where}: no calibration ({what}: topic {topic} missing)")
        if "scale" not in got:
            raise RecordingError(f"{where}: no calibration (depth scale: topic /{dev}/sensor_{sensor}/option/"
                                 "Depth Units/value missing)")
        scale = float(got["scale"].data)
        if not np.isfinite(scale) or scale <= 0:
            raise RecordingError(f"{where}: Depth Units: depth scale {scale} is not a positive number of metres")
        dcam = camera_from_info(got["depth_info"], f"{where}: depth camera_info")
        ccam = camera_from_info(got["color_info"], f"{where}: colour camera_info")
        poses = []
        for key in ("depth_tf", "color_tf"):
            tf = got.get(key)
            if tf is None:
                poses.append((np.eye(3), np.zeros(3)))
                continue
            q, t = tf.rotation, tf.translation
            try:
                poses.append((quat_matrix(q.x, q.y, q.z, q.w), np.array([t.x, t.y, t.z], float)))
            except ValueError as e:
                raise RecordingError(f"{where}: {key.replace('_', ' ')}: {e}") from None
        (Rd, td), (Rc, tc) = poses
        calib = Calibration(ccam, dcam, Rc.T @ Rd, Rc.T @ (td - tc))
        info = {"format": "realsense-bag", "color_topic": streams["Color"], "depth_topic": streams["Depth"],
                "depth_scale": scale}
    return Source(calib, _events(r, streams["Color"], streams["Depth"], budget, where, scale), info, r.close)
