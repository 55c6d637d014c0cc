"""The one pinhole camera: intrinsics, projection and back-projection (OpenCV frame: x right, y down, z forward).

Pixel (u, v) = (column, row), origin at the top-left pixel's centre. A point X = (x, y, z) in the camera frame
(metres) projects to u = fx·x/z + cx, v = fy·y/z + cy; back-projection of (u, v) at depth z is
X = ((u − cx)·z/fx, (v − cy)·z/fy, z). Pure numpy (numpy 1.26 and 2.x).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """``width``×``height`` pixels, focal lengths ``fx``, ``fy`` and principal point ``cx``, ``cy`` in pixels;
    ``depth_scale``: metres per depth unit of the sensor's images (0.001 for 16-bit millimetres)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0 and self.fx > 0 and self.fy > 0 and self.depth_scale > 0):
            raise ValueError(f"camera needs positive width, height, fx, fy and depth_scale, got {self}")

    @classmethod
    def from_info(cls, info) -> "PinholeCamera":
        """From a ``bikvil_proto.perception.CameraInfo`` (or anything with the same fields)."""
        return cls(int(info.width), int(info.height), float(info.fx), float(info.fy), float(info.cx),
                   float(info.cy), float(getattr(info, "depth_scale", 0.001)))

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int, depth_scale: float = 0.001) -> "PinholeCamera":
        K = np.asarray(K, float)
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                   depth_scale)

    @property
    def K(self) -> np.ndarray:
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def backproject(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points of pixels ``uv`` (N, 2) at depths ``z`` (N,) metres."""
        return backproject(uv, z, self.fx, self.fy, self.cx, self.cy)

    def project(self, X: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of camera-frame points ``X`` (N, 3) (NaN for z ≤ 0)."""
        X = np.atleast_2d(np.asarray(X, float))
        z = np.where(X[:, 2] > 0, X[:, 2], np.nan)
        return np.stack([self.fx * X[:, 0] / z + self.cx, self.fy * X[:, 1] / z + self.cy], axis=1)


def backproject(uv: np.ndarray, z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(N, 3) camera-frame points of pixels ``uv`` (N, 2) at depths ``z`` (N,)."""
    uv, z = np.asarray(uv, float), np.asarray(z, float)
    return np.stack([(uv[:, 0] - cx) * z / fx, (uv[:, 1] - cy) * z / fy, z], axis=1)


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """world_to_cam (4, 4) of an OpenCV camera at ``eye`` looking at ``target`` (world z up), rolled by ``roll``
    radians about its optical axis."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    R = np.stack([x, y, z])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ np.asarray(eye, float)
    return T
