"""Writing demo bundles (the inverse of :mod:`bikvil_shared.bundle`), as a directory or a zip.

    w = BundleWriter("out/demo_000", meta={...}, camera={...}, fmt="zip", rgb_video=True)
    for rgb, depth_m, mask in frames:
        w.add(rgb, depth_m, mask)
    path = w.close(hands={"left_hand": (T, 21, 3) array})

RGB goes to ``rgb.mp4`` (H.264, PyAV) or ``rgb/NNNNNN.png``; depth to ``depth/NNNNNN.png`` (16-bit, units of
``depth_scale``) or ``depth.mkv`` (FFV1 gray16le); masks to ``masks/NNNNNN.png``.
"""
from __future__ import annotations

import io
import json
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class VideoSettings:
    """H.264 encoding of ``rgb.mp4``."""

    crf: int = 16                 #: x264 constant rate factor (0 lossless … 51 worst); 16 ≈ visually lossless
    preset: str = "veryfast"      #: x264 speed/size trade-off


class _Sink:
    """Files written into a directory or a zip archive (stored uncompressed: PNG/H.264 are compressed)."""

    def __init__(self, path: Path, fmt: str):
        if fmt not in ("dir", "zip"):
            raise ValueError(f"bundle format must be 'dir' or 'zip', got {fmt!r}")
        self.fmt = fmt
        if fmt == "zip":
            self.path = path if path.suffix == ".zip" else path.with_name(path.name + ".zip")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.zf = zipfile.ZipFile(self.path, "w", zipfile.ZIP_STORED)
        else:
            self.path = path
            if path.exists():
                shutil.rmtree(path)
            path.mkdir(parents=True)

    def write(self, name: str, data: bytes) -> None:
        if self.fmt == "zip":
            self.zf.writestr(name, data)
        else:
            p = self.path / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)

    def close(self) -> None:
        if self.fmt == "zip":
            self.zf.close()


def png_bytes(img: np.ndarray) -> bytes:
    """PNG encoding of an 8-bit RGB / 8- or 16-bit gray image (RGB given in RGB order)."""
    import cv2
    if img.ndim == 3:
        img = img[:, :, ::-1]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


class _Video:
    """An in-memory video written with PyAV."""

    def __init__(self, container_fmt: str, codec: str, pix_fmt: str, w: int, h: int, fps: float,
                 options: dict | None = None):
        import av
        from fractions import Fraction
        self.buf = io.BytesIO()
        self.c = av.open(self.buf, "w", format=container_fmt)
        self.s = self.c.add_stream(codec, rate=Fraction(fps).limit_denominator(1000), options=options or {})
        self.s.width, self.s.height, self.s.pix_fmt = w, h, pix_fmt
        self.av = av

    def add(self, img: np.ndarray, fmt: str) -> None:
        frame = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format=fmt)
        for p in self.s.encode(frame):
            self.c.mux(p)

    def close(self) -> bytes:
        for p in self.s.encode():
            self.c.mux(p)
        self.c.close()
        return self.buf.getvalue()


class BundleWriter:
    """Streams frames into a new bundle; ``meta``/``camera`` are the JSON dicts of docs/bundle.md."""

    def __init__(self, path: str | Path, meta: dict, camera: dict, fmt: str = "dir", rgb_video: bool = True,
                 depth_video: bool = False, video: VideoSettings = VideoSettings()):
        self.sink = _Sink(Path(path), fmt)
        self.meta, self.camera = dict(meta), dict(camera)
        self.w, self.h = int(camera["width"]), int(camera["height"])
        self.scale = float(camera.get("depth_scale", 0.001))
        if rgb_video and (self.w % 2 or self.h % 2):
            raise ValueError(f"H.264 needs even image sizes, got {self.w}×{self.h}")
        fps = float(meta["fps"])
        self.rgb_vid = _Video("mp4", "libx264", "yuv420p", self.w, self.h, fps,
                              {"crf": str(video.crf), "preset": video.preset}) if rgb_video else None
        self.depth_vid = _Video("matroska", "ffv1", "gray16le", self.w, self.h, fps) if depth_video else None
        self.n = 0

    def add(self, rgb: np.ndarray, depth_m: np.ndarray, mask: np.ndarray | None = None) -> None:
        """One frame: rgb (H, W, 3) uint8, depth (H, W) metres (NaN/0/inf = unknown), mask (H, W) uint8 ids."""
        with np.errstate(invalid="ignore"):
            d = np.where(np.isfinite(depth_m) & (depth_m > 0), np.round(depth_m / self.scale), 0)
        d = np.clip(d, 0, 65535).astype(np.uint16)
        name = f"{self.n:06d}.png"
        if self.rgb_vid:
            self.rgb_vid.add(rgb, "rgb24")
        else:
            self.sink.write(f"rgb/{name}", png_bytes(rgb))
        if self.depth_vid:
            self.depth_vid.add(d, "gray16le")
        else:
            self.sink.write(f"depth/{name}", png_bytes(d))
        if mask is not None:
            self.sink.write(f"masks/{name}", png_bytes(mask.astype(np.uint8)))
        self.n += 1

    def close(self, hands: dict[str, np.ndarray] | None = None) -> Path:
        """Finish videos, write meta.json (segment defaults to all frames), camera.json and hands.npz."""
        if self.rgb_vid:
            self.sink.write("rgb.mp4", self.rgb_vid.close())
        if self.depth_vid:
            self.sink.write("depth.mkv", self.depth_vid.close())
        meta = dict(self.meta)
        meta.setdefault("segment", [0, self.n])
        self.sink.write("meta.json", json.dumps(meta, indent=1).encode())
        self.sink.write("camera.json", json.dumps(self.camera, indent=1).encode())
        if hands:
            buf = io.BytesIO()
            np.savez(buf, **{k: np.asarray(v, np.float32) for k, v in hands.items()})
            self.sink.write("hands.npz", buf.getvalue())
        self.sink.close()
        return self.sink.path


class StereoBundleWriter:
    """Streams left/right colour pairs into a stereo bundle (``stereo.json`` instead of camera.json and depth)."""

    def __init__(self, path: str | Path, meta: dict, stereo: dict, fmt: str = "dir", video: bool = False,
                 settings: VideoSettings = VideoSettings()):
        self.sink = _Sink(Path(path), fmt)
        self.meta, self.stereo = dict(meta), dict(stereo)
        w, h = int(stereo["left"]["width"]), int(stereo["left"]["height"])
        opts = {"crf": str(settings.crf), "preset": settings.preset}
        self.vids = {side: _Video("mp4", "libx264", "yuv420p", w, h, float(meta["fps"]), opts)
                     for side in ("left", "right")} if video else None
        self.n = 0

    def add(self, left: np.ndarray, right: np.ndarray, mask: np.ndarray | None = None) -> None:
        name = f"{self.n:06d}.png"
        for side, img in (("left", left), ("right", right)):
            if self.vids:
                self.vids[side].add(img, "rgb24")
            else:
                self.sink.write(f"{side}/{name}", png_bytes(img))
        if mask is not None:
            self.sink.write(f"masks/{name}", png_bytes(mask.astype(np.uint8)))
        self.n += 1

    def close(self) -> Path:
        if self.vids:
            for side, v in self.vids.items():
                self.sink.write(f"{side}.mp4", v.close())
        meta = dict(self.meta)
        meta.setdefault("segment", [0, self.n])
        self.sink.write("meta.json", json.dumps(meta, indent=1).encode())
        self.sink.write("stereo.json", json.dumps(self.stereo, indent=1).encode())
        self.sink.close()
        return self.sink.path
