"""Depth registered into the colour camera.

For every depth pixel (u, v) with depth z (metres along the depth camera's optical axis):

1. undistort: (x, y) = the normalised image coordinates of the depth camera (``cv2.undistortPoints``, OpenCV
   distortion model of the depth camera), so the ray is (x, y, 1);
2. back-project: X_d = z · (x, y, 1);
3. transform: X_c = R · X_d + t (the depth→colour extrinsics, metres);
4. project: (u', v') = the colour camera's distorted pixel of X_c (``cv2.projectPoints``).

Each point is splatted onto the ``splat × splat`` colour pixels nearest to (u', v') (splat = ⌈f_colour / f_depth⌉,
at most 3: a colour camera with finer pixels than the depth camera gets no holes between neighbouring depth
pixels; 1 × 1, the nearest pixel, when the colour pixels are not finer) and the
**nearest surface wins** (smallest colour-camera depth Z_c per pixel). Pixels nothing lands on are 0 (unknown).
The result is Z_c, the depth along the colour camera's optical axis, which is what a bundle stores.
"""
from __future__ import annotations

import numpy as np

from .common import Camera


def depth_rays(cam: Camera) -> np.ndarray:
    """(H, W, 2) normalised undistorted coordinates (x, y) of every pixel of ``cam`` (ray = (x, y, 1))."""
    import cv2
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    px = np.stack([u.ravel(), v.ravel()], axis=-1)[:, None, :]
    if cam.dist.size and np.any(cam.dist != 0):
        xy = cv2.undistortPoints(px, cam.K, cam.dist, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                                                 20, 1e-9))
    else:
        xy = (px - cam.K[:2, 2]) / np.diag(cam.K)[:2]
    return xy.reshape(cam.height, cam.width, 2)


class DepthRegistration:
    """Registers depth images of one depth camera into one colour camera (rays are computed once)."""

    def __init__(self, depth_cam: Camera, color_cam: Camera, R: np.ndarray, t: np.ndarray, splat: int | None = None):
        self.dc, self.cc = depth_cam, color_cam
        self.R, self.t = np.asarray(R, np.float64), np.asarray(t, np.float64).reshape(3)
        self.rays = depth_rays(depth_cam)
        # a colour pixel smaller than a depth pixel (focal length ratio > 1) needs 2×2 splats to leave no holes
        ratio = color_cam.K[0, 0] / depth_cam.K[0, 0]
        self.splat = int(splat) if splat else (1 if ratio <= 1.0 + 1e-6 else int(np.ceil(min(ratio, 3.0))))

    def __call__(self, depth_m: np.ndarray) -> np.ndarray:
        """(h, w) depth in metres of the depth camera (0/NaN unknown) → (H, W) float32 metres in the colour camera."""
        import cv2
        if depth_m.shape != (self.dc.height, self.dc.width):
            raise ValueError(f"depth image is {depth_m.shape[1]}×{depth_m.shape[0]}, the depth camera's "
                             f"calibration is {self.dc.width}×{self.dc.height}")
        z = np.asarray(depth_m, np.float64)
        ok = np.isfinite(z) & (z > 0)
        X = np.concatenate([self.rays[ok] * z[ok, None], z[ok, None]], axis=1)       # depth camera, metres
        Xc = X @ self.R.T + self.t
        front = Xc[:, 2] > 1e-6
        Xc = Xc[front]
        H, W = self.cc.height, self.cc.width
        out = np.full(H * W, np.inf)
        if len(Xc):
            if self.cc.dist.size and np.any(self.cc.dist != 0):
                uv, _ = cv2.projectPoints(Xc, np.zeros(3), np.zeros(3), self.cc.K, self.cc.dist)
                uv = uv.reshape(-1, 2)
            else:
                uv = (Xc[:, :2] / Xc[:, 2:3]) * np.diag(self.cc.K)[:2] + self.cc.K[:2, 2]
            zc = Xc[:, 2]
            offs = range(self.splat)
            base = np.floor(uv - (self.splat - 1) / 2.0 + 0.5).astype(np.int64)   # nearest splat×splat block
            for du in offs:
                for dv in offs:
                    uu, vv = base[:, 0] + du, base[:, 1] + dv
                    inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
                    np.minimum.at(out, vv[inside] * W + uu[inside], zc[inside])
        out[~np.isfinite(out)] = 0.0
        return out.reshape(H, W).astype(np.float32)
