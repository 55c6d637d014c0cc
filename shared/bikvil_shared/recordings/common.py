"""What every recording reader shares: the error, the limits, camera models and colour/depth pairing.

A reader turns a camera's own recording into a time-ordered stream of *events* — ``("color" | "depth", t,
payload)`` with ``t`` in seconds on the recording's clock and ``payload`` a zero-argument function that decodes
the image — plus the calibration. :func:`pair_frames` pairs each colour image with the nearest depth image in
time (at most ``pair_tolerance_s`` apart, each depth image used once) while the events stream in, so nothing but
a window of ``pair_tolerance_s`` is held. Limits are checked as frames arrive, before the rest is decoded.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields
from typing import Callable, Iterable, Iterator

import numpy as np


class RecordingError(ValueError):
    """A recording that cannot be imported; the message names the file, the stream/topic and the problem."""


class RecordingLimitError(RecordingError):
    """A recording over one of :class:`RecordingLimits` (ingest answers 413)."""


@dataclass
class RecordingLimits:
    """Caps and tolerances of reading recordings (environment ``BIKVIL_RECORDING_<NAME>``, e.g. ``..._MAX_FRAMES``).

    Checked while reading, so a recording over a limit is refused before the rest of it is decoded.
    """

    max_frames: int = 18_000            #: most colour/depth pairs (10 min at 30 fps)
    max_pixels: int = 4096 * 3072       #: most pixels of one image (the Azure Kinect's largest colour mode)
    max_decoded_bytes: int = 64 * 1024**3  #: most decoded image bytes over the whole recording (64 GiB)
    max_messages: int = 2_000_000       #: most container packets/messages read
    pair_tolerance_s: float = 0.020     #: colour/depth further apart never pair (20 ms: < 1 frame at 30 fps)
    max_width: int = 0                  #: colour (and registered depth) scaled down to at most this width; 0 = keep

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **override) -> "RecordingLimits":
        """Limits from ``BIKVIL_RECORDING_*`` variables (the shared settings loader); ``override`` wins (None =
        not given); ValueError names a bad variable or value."""
        from ..settings import load
        lim = load(cls, "recording", env, **{k: v for k, v in override.items() if v is not None})
        for f in fields(cls):
            if getattr(lim, f.name) < 0 or (f.name != "max_width" and getattr(lim, f.name) == 0):
                raise ValueError(f"recording limit {f.name} must be positive, got {getattr(lim, f.name)}")
        return lim


@dataclass
class Camera:
    """A camera model: pinhole ``K`` (3×3, pixels, OpenCV convention: pixel centres at integers), distortion
    ``dist`` (OpenCV order k1 k2 p1 p2 [k3 [k4 k5 k6]]; empty = none) and the image size."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def scaled(self, s: float) -> "Camera":
        """The same camera for an image scaled by ``s`` (pixel centres: u' = (u + ½)·s − ½)."""
        K = self.K.copy()
        K[0, 0] *= s
        K[1, 1] *= s
        K[0, 2] = (K[0, 2] + 0.5) * s - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * s - 0.5
        return Camera(K, self.dist.copy(), int(round(self.width * s)), int(round(self.height * s)))

    def camera_json(self, depth_scale: float = 0.001) -> dict:
        """camera.json of a bundle (docs/bundle.md) for this camera, without its distortion."""
        return {"fx": float(self.K[0, 0]), "fy": float(self.K[1, 1]), "cx": float(self.K[0, 2]),
                "cy": float(self.K[1, 2]), "width": int(self.width), "height": int(self.height),
                "depth_scale": float(depth_scale)}


@dataclass
class Calibration:
    """Colour and depth cameras and the rigid motion x_colour = R · x_depth + t (metres).

    ``depth_camera`` is None when the depth images are already registered to the colour camera."""

    color: Camera
    depth_camera: Camera | None = None
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))


Event = tuple[str, float, Callable[[], np.ndarray]]


@dataclass
class Source:
    """An opened recording: its calibration, its time-ordered events, what it is (``info``) and how to close it."""

    calib: Calibration
    events: Iterator[Event]
    info: dict
    close: Callable[[], None] = lambda: None


@dataclass
class Frame:
    """One colour image with its depth: rgb (H, W, 3) uint8; depth (h, w) float32 metres (0 or NaN = unknown)
    in the depth camera (or already registered); ``t`` the colour image's time (s), ``dt`` depth − colour (s)."""

    t: float
    rgb: np.ndarray
    depth: np.ndarray
    dt: float


class Budget:
    """Counts what a reader has read and raises :class:`RecordingError` as soon as a limit is passed."""

    def __init__(self, limits: RecordingLimits, where: str):
        self.lim, self.where = limits, where
        self.messages = self.decoded = self.frames = 0

    def message(self) -> None:
        self.messages += 1
        if self.messages > self.lim.max_messages:
            raise RecordingLimitError(f"{self.where}: more than {self.lim.max_messages} messages/packets "
                                 "(limit max_messages)")

    def image(self, width: int, height: int, bytes_per_pixel: int, what: str) -> None:
        """Called with an image's size *before* it is decoded."""
        if width <= 0 or height <= 0:
            raise RecordingError(f"{self.where}: {what}: image size {width}×{height} is empty")
        if width * height > self.lim.max_pixels:
            raise RecordingLimitError(f"{self.where}: {what}: {width}×{height} image has more than "
                                 f"{self.lim.max_pixels} pixels (limit max_pixels)")
        self.decoded += width * height * bytes_per_pixel
        if self.decoded > self.lim.max_decoded_bytes:
            raise RecordingLimitError(f"{self.where}: decoded images exceed {self.lim.max_decoded_bytes} bytes "
                                 "(limit max_decoded_bytes)")

    def frame(self) -> None:
        self.frames += 1
        if self.frames > self.lim.max_frames:
            raise RecordingLimitError(f"{self.where}: more than {self.lim.max_frames} colour/depth frames "
                                 "(limit max_frames; cut the recording with --start/--end)")


def pair_frames(events: Iterable[Event], tol: float, budget: Budget, window: tuple[float, float] | None = None,
                where: str = "") -> Iterator[Frame]:
    """Pair colour with the nearest depth within ``tol`` seconds, streaming.

    ``events`` must be in nondecreasing time up to ``tol`` (container order). ``window`` = (start, end) seconds
    from the first colour image keeps only colour images inside it. Raises RecordingError when a colour stream or
    a depth stream is missing, or when no pair is within ``tol``."""
    colors: deque = deque()
    depths: deque = deque()
    seen = {"color": 0, "depth": 0}
    t0: list[float] = []
    best_gap = [np.inf]
    emitted = 0

    def resolve(c) -> Frame | None:
        tc, dec = c
        cand = [(abs(td - tc), i) for i, (td, _d) in enumerate(depths) if abs(td - tc) <= tol]
        near = min((abs(td - tc) for td, _d in depths), default=np.inf)
        best_gap[0] = min(best_gap[0], near)
        if not cand:
            return None
        _, i = min(cand)
        td, ddec = depths[i]
        del depths[i]
        rgb = dec()
        depth = ddec()
        return Frame(tc, rgb, depth, td - tc)

    def keep(tc: float) -> bool:
        if not t0:
            t0.append(tc)
        if window is None:
            return True
        rel = tc - t0[0]
        return window[0] <= rel < window[1]

    for kind, t, dec in events:
        seen[kind] += 1
        if kind == "color":
            if keep(t):
                colors.append((t, dec))
        else:
            depths.append((t, dec))
        # colour images more than tol older than the newest event can be decided now
        while colors and colors[0][0] < t - tol:
            f = resolve(colors.popleft())
            if f is not None:
                budget.frame()
                emitted += 1
                yield f
        while depths and (not colors or depths[0][0] < colors[0][0] - tol) and depths[0][0] < t - 2 * tol:
            depths.popleft()
        if window is not None and t0 and t - t0[0] > window[1] + tol and not colors:
            break
    while colors:
        f = resolve(colors.popleft())
        if f is not None:
            budget.frame()
            emitted += 1
            yield f
    if seen["color"] == 0:
        raise RecordingError(f"{where}: no colour stream (no colour image in the recording)")
    if seen["depth"] == 0:
        raise RecordingError(f"{where}: no depth stream (no depth image in the recording)")
    if emitted == 0 and window is None:
        raise RecordingError(f"{where}: colour and depth never pair within {tol * 1000:.0f} ms (setting "
                             f"pair_tolerance_s; closest pair {best_gap[0] * 1000:.0f} ms apart)")
