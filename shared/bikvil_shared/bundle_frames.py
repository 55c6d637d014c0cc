"""Frame sequences inside a demo bundle: PNG folders, videos (PyAV) and stereo pairs (OpenCV SGBM).

Every sequence knows its frame count up front and decodes frames only when asked.
OpenCV and PyAV are imported on first use so that ``bikvil_shared`` imports without them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np

from .bundle_store import BundleError, Store


def _cv2():
    import cv2
    return cv2


class PngFrames:
    """``folder/000000.png, 000001.png, ...`` (numbered from 0 without gaps)."""

    def __init__(self, store: Store, folder: str, kind: str):
        self.store, self.folder, self.kind = store, folder, kind
        names = [n for n in store.listdir(folder) if n.lower().endswith(".png")]
        numbers = []
        for n in names:
            stem = n[len(folder) + 1:-4]
            if not stem.isdigit():
                raise BundleError(f"{store.label}: {n}: frame files must be named by number, e.g. 000000.png")
            numbers.append(int(stem))
        order = sorted(range(len(names)), key=lambda i: numbers[i])
        self.names = [names[i] for i in order]
        for i, k in enumerate(sorted(numbers)):
            if k != i:
                raise BundleError(f"{store.label}: {folder}/: frame {i:06d}.png missing (frames must be numbered "
                                  f"0..N-1 without gaps; found {k:06d}.png next)")
        self.count = len(self.names)

    def read(self, i: int) -> tuple[str, np.ndarray]:
        name, _data, img = self.read_png(i)
        return name, img

    def read_png(self, i: int) -> tuple[str, bytes, np.ndarray]:
        """(file name, the file's bytes, the decoded image as OpenCV gives it: BGR colour)."""
        name = self.names[i]
        data = self.store.read(name)
        img = _cv2().imdecode(np.frombuffer(data, np.uint8), _cv2().IMREAD_UNCHANGED)
        if img is None:
            raise BundleError(f"{self.store.label}: {name}: not a readable PNG image")
        return name, data, img

    def iter(self, start: int, stop: int, step: int) -> Iterator[tuple[str, np.ndarray]]:
        for i in range(start, stop, step):
            yield self.read(i)


class VideoFrames:
    """One video stream of a file in the bundle (``rgb.mp4`` H.264, ``depth.mkv`` FFV1 gray16le, ...)."""

    def __init__(self, store: Store, name: str, kind: str):
        import av
        self.av = av
        self.store, self.name, self.kind = store, name, kind
        self._open = store.media(name)
        try:
            with av.open(self._open()) as c:
                if not c.streams.video:
                    raise BundleError(f"{store.label}: {name}: holds no video stream")
                s = c.streams.video[0]
                self.count = sum(1 for p in c.demux(s) if p.size)
                self.pix_fmt = s.codec_context.pix_fmt
        except BundleError:
            raise
        except (av.FFmpegError, ValueError, OSError, IndexError) as e:
            raise BundleError(f"{store.label}: {name}: not a readable video ({e})") from None
        if self.count == 0:
            raise BundleError(f"{store.label}: {name}: the video has no frames")

    def _to_array(self, frame) -> np.ndarray:
        if self.kind == "depth":
            if frame.format.name not in ("gray16le", "gray16be"):
                raise BundleError(f"{self.store.label}: {self.name}: depth video pixel format is "
                                  f"{frame.format.name}, expected gray16le (16-bit, e.g. FFV1)")
            return frame.to_ndarray(format="gray16le")
        return frame.to_ndarray(format="rgb24")

    def iter(self, start: int, stop: int, step: int) -> Iterator[tuple[str, np.ndarray]]:
        wanted = set(range(start, stop, step))
        if not wanted:
            return
        last = max(wanted)
        label = f"{self.name}"
        try:
            with self.av.open(self._open()) as c:
                for i, frame in enumerate(c.decode(video=0)):
                    if i in wanted:
                        yield f"{label} frame {i}", self._to_array(frame)
                    if i >= last:
                        return
        except BundleError:
            raise
        except (self.av.FFmpegError, ValueError, OSError) as e:
            raise BundleError(f"{self.store.label}: {self.name}: decoding failed ({e})") from None
        raise BundleError(f"{self.store.label}: {self.name}: ended before frame {last} "
                          f"(the container promised {self.count} frames)")

    def read(self, i: int) -> tuple[str, np.ndarray]:
        return next(self.iter(i, i + 1, 1))


def frames_of(store: Store, base: str, kind: str, video_exts: tuple[str, ...]):
    """The sequence called ``base`` — a video ``base.<ext>`` or a PNG folder ``base/`` — or None if absent."""
    for ext in video_exts:
        if store.exists(f"{base}.{ext}"):
            return VideoFrames(store, f"{base}.{ext}", kind)
    if store.listdir(base):
        return PngFrames(store, base, kind)
    return None


@dataclass(frozen=True)
class StereoSettings:
    """OpenCV StereoSGBM parameters for stereo bundles (depth = fx · baseline / disparity)."""

    num_disparities: int = 128       #: disparity search range in pixels (a multiple of 16)
    min_disparity: int = 0           #: smallest disparity searched
    block_size: int = 5              #: matching window side in pixels (odd)
    uniqueness_ratio: int = 10       #: % margin by which the best match must beat the second best
    speckle_window: int = 100        #: largest speckle region (pixels) removed as noise
    speckle_range: int = 2           #: disparity variation inside one connected region
    disp12_max_diff: int = 1         #: left-right consistency tolerance in pixels
    min_depth_m: float = 0.05        #: depths nearer than this are discarded (NaN)
    max_depth_m: float = 10.0        #: depths farther than this are discarded (NaN)


class StereoDepth:
    """Rectifies left/right pairs and computes left-camera depth with StereoSGBM.

    ``calib``: left K1, dist1, right K2, dist2, R, T (x_right = R x_left + T, metres), image size.
    The resulting camera is the rectified left camera (``self.K``).
    """

    def __init__(self, K1, d1, K2, d2, R, T, size: tuple[int, int], settings: StereoSettings):
        cv2 = _cv2()
        self.settings = settings
        w, h = size
        simple = (np.allclose(R, np.eye(3), atol=1e-9) and abs(T[1]) < 1e-9 and abs(T[2]) < 1e-9
                  and np.allclose(K1, K2) and not np.any(d1) and not np.any(d2) and T[0] < 0)
        if simple:                      # already rectified: right camera displaced along +x of the left one
            self.maps = None
            self.K = np.asarray(K1, float)
            self.baseline = float(-T[0])
        else:
            R1, R2, P1, P2, _Q, _r1, _r2 = cv2.stereoRectify(K1, d1, K2, d2, (w, h), R, np.reshape(T, (3, 1)), alpha=0,
                                                             flags=cv2.CALIB_ZERO_DISPARITY)
            self.maps = (cv2.initUndistortRectifyMap(K1, d1, R1, P1, (w, h), cv2.CV_32FC1),
                         cv2.initUndistortRectifyMap(K2, d2, R2, P2, (w, h), cv2.CV_32FC1))
            self.K = P1[:3, :3].copy()
            self.baseline = float(abs(P2[0, 3] / P2[0, 0]))
        s = settings
        self.sgbm = cv2.StereoSGBM_create(
            minDisparity=s.min_disparity, numDisparities=s.num_disparities, blockSize=s.block_size,
            P1=8 * 3 * s.block_size ** 2, P2=32 * 3 * s.block_size ** 2, disp12MaxDiff=s.disp12_max_diff,
            uniquenessRatio=s.uniqueness_ratio, speckleWindowSize=s.speckle_window,
            speckleRange=s.speckle_range, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)

    def compute(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rectified left RGB, depth in metres with NaN where unknown)."""
        cv2 = _cv2()
        if self.maps is not None:
            (m1x, m1y), (m2x, m2y) = self.maps
            left = cv2.remap(left, m1x, m1y, cv2.INTER_LINEAR)
            right = cv2.remap(right, m2x, m2y, cv2.INTER_LINEAR)
        disp = self.sgbm.compute(cv2.cvtColor(left, cv2.COLOR_RGB2GRAY),
                                 cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)).astype(np.float32) / 16.0
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(disp > 0, self.K[0, 0] * self.baseline / disp, np.nan).astype(np.float32)
        s = self.settings
        depth[(depth < s.min_depth_m) | (depth > s.max_depth_m)] = np.nan
        return left, depth
