"""Optional rendering of a MuJoCo reproduction to an mp4 (PyAV, H.264), headless.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` (``egl`` for a GPU-less Mesa EGL, ``osmesa``); set it
before mujoco is first imported. Without a working backend :class:`RenderUnavailable` says so, and the
reproduction runs without video.

    rec = VideoRecorder(plant, "out.mp4")      # plant: MujocoPlant
    run_offline(..., on_step=lambda c, r, p: rec.capture())
    rec.close()
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class RenderUnavailable(RuntimeError):
    """No OpenGL context for MuJoCo's renderer here."""


@dataclass
class VideoSettings:
    """Video settings."""

    #: frame size, pixels
    width: int = 640
    height: int = 480
    #: frames per second of the video (a frame every 1/fps s of simulated time)
    fps: int = 25
    #: camera: look-at point (robot base frame), distance (m), azimuth and elevation (deg)
    lookat: tuple[float, float, float] = (0.4, 0.0, 1.0)
    distance: float = 2.2
    azimuth: float = 160.0
    elevation: float = -25.0
    codec: str = "libx264"


class VideoRecorder:
    """Renders the plant's scene every 1/fps s of simulated time into an mp4 file."""

    def __init__(self, plant, path: str, settings: VideoSettings | None = None):
        import mujoco

        self.s = settings or VideoSettings()
        self.plant = plant
        self._model = None
        self._renderer()
        self.cam = mujoco.MjvCamera()
        self.cam.lookat[:] = self.s.lookat
        self.cam.distance, self.cam.azimuth, self.cam.elevation = self.s.distance, self.s.azimuth, self.s.elevation
        import av

        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream(self.s.codec, rate=self.s.fps)
        self.stream.width, self.stream.height = self.s.width, self.s.height
        self.stream.pix_fmt = "yuv420p"
        self.next_t = 0.0
        self.frames = 0

    def _renderer(self):
        """The renderer for the plant's current model (the plant rebuilds it on a new scene)."""
        import mujoco

        if self._model is not self.plant.model:
            if self._model is not None:
                self.renderer.close()
            try:
                self.renderer = mujoco.Renderer(self.plant.model, self.s.height, self.s.width)
            except Exception as e:  # no GL backend (MUJOCO_GL unset or unusable)
                raise RenderUnavailable(f"MuJoCo cannot render here ({type(e).__name__}: {e}); "
                                        f"set MUJOCO_GL=egl or osmesa") from None
            self._model = self.plant.model
        return self.renderer

    def capture(self) -> None:
        """Add a frame if 1/fps s of simulated time passed since the last one."""
        import av

        if self.plant.t + 1e-9 < self.next_t:
            return
        self.next_t += 1.0 / self.s.fps
        r = self._renderer()
        r.update_scene(self.plant.data, self.cam)
        img = np.ascontiguousarray(r.render())
        for pkt in self.stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
            self.container.mux(pkt)
        self.frames += 1

    def close(self) -> None:
        for pkt in self.stream.encode():
            self.container.mux(pkt)
        self.container.close()
        self.renderer.close()
