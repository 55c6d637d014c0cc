"""Azure Kinect recordings (k4arecorder's Matroska files), read with PyAV.

Tracks: ``COLOR`` (MJPG, or raw BGRA / NV12 / YUY2), ``DEPTH`` (16-bit millimetres along the depth camera's
optical axis, stored big-endian as gray16be; 0 = no depth), ``IR`` (ignored); the attachment
``calibration.json`` holds the device calibration (k4a's raw format):

- ``CalibrationInformation.Cameras[*]`` with ``Purpose`` ``CALIBRATION_CameraPurposeDepth`` / ``...PhotoVideo``;
- ``Intrinsics.ModelParameters`` = cx, cy, fx, fy (divided by the sensor's width/height, (0, 0) the top left
  corner of the top left pixel), k1…k6, codx, cody, p2, p1 — the rational Brown–Conrady model, which is OpenCV's
  with coefficients (k1, k2, p1, p2, k3, k4, k5, k6);
- ``Rt`` = the camera's pose relative to the depth camera: x_camera = R · x_depth + t (R row-major, t metres).

The per-mode pinhole is k4a's: f = f_n · B, c = c_n · B − crop − ½ with B the mode's calibration resolution and
``crop`` its crop offset (tables below, from the sensor modes: colour is cut from a 4:3 image, NFOV depth from
the middle of the 1024² depth sensor).
"""
from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Iterator

import numpy as np

from .common import Budget, Calibration, Camera, RecordingError, Source

#: depth image size → (calibration resolution, crop offset) of the Azure Kinect's depth modes
DEPTH_MODES = {(320, 288): ((512, 512), (96, 90)), (640, 576): ((1024, 1024), (192, 180)),
               (512, 512): ((512, 512), (0, 0)), (1024, 1024): ((1024, 1024), (0, 0))}
#: colour image height → (calibration resolution, crop offset) of the colour modes (width × ¾ width, centred)
COLOR_MODES = {720: ((1280, 960), (0, 120)), 1080: ((1920, 1440), (0, 180)), 1440: ((2560, 1920), (0, 240)),
               1536: ((2048, 1536), (0, 0)), 2160: ((3840, 2880), (0, 360)), 3072: ((4096, 3072), (0, 0))}
#: colour codecs/pixel formats k4arecorder writes, as PyAV names them
COLOR_FORMATS = {"mjpeg", "bgra", "nv12", "yuyv422"}

EBML_MAGIC = b"\x1a\x45\xdf\xa3"


def _vint(data: bytes, pos: int, strip: bool) -> tuple[int, int]:
    """An EBML variable-length integer at ``pos``: (value, next position); -1 = unknown size."""
    if pos >= len(data):
        raise EOFError
    first = data[pos]
    n = next((i for i in range(8) if first & (0x80 >> i)), None)
    if n is None or pos + n + 1 > len(data):
        raise EOFError
    v = first & (0xFF >> (n + 1)) if strip else first
    for b in data[pos + 1:pos + n + 1]:
        v = (v << 8) | b
    if strip and v == (1 << (7 * (n + 1))) - 1:
        v = -1
    return v, pos + n + 1


def check_complete(head: bytes, size: int, where: str) -> None:
    """Refuse a Matroska file shorter than its Segment says (a truncated copy or upload)."""
    try:
        _id, p = _vint(head, 0, strip=False)
        hsize, p = _vint(head, p, strip=True)
        p += hsize
        seg_id, p = _vint(head, p, strip=False)
        seg_size, p = _vint(head, p, strip=True)
    except EOFError:
        raise RecordingError(f"{where}: truncated Matroska file (ends inside its header)") from None
    if seg_id != 0x18538067:
        raise RecordingError(f"{where}: not a Matroska file (no Segment after the EBML header)")
    if seg_size >= 0 and p + seg_size > size:
        raise RecordingError(f"{where}: truncated Matroska file: the Segment needs {p + seg_size} bytes, the "
                             f"file has {size}")


def _mode_camera(params: list[float], size: tuple[int, int], mode: tuple, what: str, where: str) -> Camera:
    if len(params) < 14:
        raise RecordingError(f"{where}: calibration.json: {what} camera has {len(params)} model parameters, "
                             "the Brown–Conrady model needs 14")
    (bw, bh), (ox, oy) = mode
    cx, cy, fx, fy = params[0] * bw - ox - 0.5, params[1] * bh - oy - 0.5, params[2] * bw, params[3] * bh
    k1, k2, k3, k4, k5, k6, _codx, _cody, p2, p1 = params[4:14]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    return Camera(K, np.array([k1, k2, p1, p2, k3, k4, k5, k6], np.float64), size[0], size[1])


def parse_calibration(cal: dict, color_size: tuple[int, int], depth_size: tuple[int, int],
                      where: str) -> Calibration:
    """Both cameras for the recorded modes and the depth→colour extrinsics from k4a's calibration JSON."""
    try:
        cams = {c["Purpose"]: c for c in cal["CalibrationInformation"]["Cameras"]}
        d = cams["CALIBRATION_CameraPurposeDepth"]
        c = cams["CALIBRATION_CameraPurposePhotoVideo"]
        dp = [float(x) for x in d["Intrinsics"]["ModelParameters"]]
        cp = [float(x) for x in c["Intrinsics"]["ModelParameters"]]
        Rd, td = np.array(d["Rt"]["Rotation"], float).reshape(3, 3), np.array(d["Rt"]["Translation"], float)
        Rc, tc = np.array(c["Rt"]["Rotation"], float).reshape(3, 3), np.array(c["Rt"]["Translation"], float)
    except (KeyError, TypeError, ValueError) as e:
        raise RecordingError(f"{where}: calibration.json: not an Azure Kinect calibration (missing or bad "
                             f"{e})") from None
    if depth_size not in DEPTH_MODES:
        raise RecordingError(f"{where}: DEPTH track: {depth_size[0]}×{depth_size[1]} is no Azure Kinect depth mode "
                             f"(known: {', '.join(f'{w}×{h}' for w, h in DEPTH_MODES)})")
    if color_size[1] not in COLOR_MODES or COLOR_MODES[color_size[1]][0][0] != color_size[0]:
        raise RecordingError(f"{where}: COLOR track: {color_size[0]}×{color_size[1]} is no Azure Kinect colour mode")
    dcam = _mode_camera(dp, depth_size, DEPTH_MODES[depth_size], "depth", where)
    ccam = _mode_camera(cp, color_size, COLOR_MODES[color_size[1]], "colour", where)
    # both poses are relative to the same reference: x_c = Rc Rdᵀ (x_d − td) + tc
    R = Rc @ Rd.T
    return Calibration(ccam, dcam, R, tc - R @ td)


def _track(container, title: str, key: str):
    for s in container.streams.video:
        if s.metadata.get("title") == title or key in s.metadata:
            return s
    return None


def read_mkv(src: str | Path | bytes, budget: Budget, where: str) -> Source:
    """Open an Azure Kinect MKV: calibration and time-ordered colour/depth events. RecordingError on any
    problem (missing track, unsupported pixel format, no calibration, truncated or corrupt file)."""
    import av
    if isinstance(src, (bytes, bytearray)):
        head, size, fobj = bytes(src[:4096]), len(src), io.BytesIO(src)
    elif isinstance(src, (str, Path)):
        with open(src, "rb") as f:
            head = f.read(4096)
        size, fobj = Path(src).stat().st_size, str(src)
    else:
        raise TypeError("read_mkv takes a path or bytes")
    check_complete(head, size, where)
    try:
        c = av.open(fobj)
    except (av.error.FFmpegError, OSError) as e:
        raise RecordingError(f"{where}: not a readable Matroska file ({e})") from None
    try:
        color, depth = _track(c, "COLOR", "K4A_COLOR_TRACK"), _track(c, "DEPTH", "K4A_DEPTH_TRACK")
        if depth is None:
            raise RecordingError(f"{where}: no depth stream (no DEPTH track; record with a depth mode, not OFF)")
        if color is None:
            raise RecordingError(f"{where}: no colour stream (no COLOR track; record with a colour resolution)")
        dfmt = depth.codec_context.pix_fmt
        if depth.codec_context.name != "rawvideo" or dfmt not in ("gray16be", "gray16le"):
            raise RecordingError(f"{where}: DEPTH track: depth as {depth.codec_context.name}/{dfmt} is not "
                                 "supported (need 16-bit millimetres, gray16be)")
        cfmt = color.codec_context.name if color.codec_context.name != "rawvideo" else color.codec_context.pix_fmt
        if cfmt not in COLOR_FORMATS:
            raise RecordingError(f"{where}: COLOR track: colour as {cfmt} is not supported (need MJPG, BGRA, NV12 "
                                 "or YUY2)")
        att = [a for a in c.streams.attachments if a.name == "calibration.json" or
               a.metadata.get("filename") == "calibration.json"]
        if not att:
            raise RecordingError(f"{where}: no calibration (attachment calibration.json missing)")
        try:
            cal = json.loads(bytes(att[0].data).rstrip(b"\x00").decode())
        except (ValueError, UnicodeDecodeError) as e:
            raise RecordingError(f"{where}: calibration.json: not JSON ({e})") from None
        csize = (color.codec_context.width, color.codec_context.height)
        dsize = (depth.codec_context.width, depth.codec_context.height)
        calib = parse_calibration(cal, csize, dsize, where)
        info = {"format": "azure-kinect-mkv", "color_mode": color.metadata.get("K4A_COLOR_MODE", ""),
                "depth_mode": depth.metadata.get("K4A_DEPTH_MODE", ""),
                "serial": c.metadata.get("K4A_DEVICE_SERIAL_NUMBER", "")}
    except BaseException:
        c.close()
        raise
    return Source(calib, _events(c, color, depth, budget, where), info, c.close)


def _events(c, color, depth, budget: Budget, where: str) -> Iterator:
    import av
    cw, ch = color.codec_context.width, color.codec_context.height
    dw, dh = depth.codec_context.width, depth.codec_context.height

    def decode(stream, pkt, what):
        def run():
            try:
                frames = stream.codec_context.decode(pkt)
            except av.error.FFmpegError as e:
                raise RecordingError(f"{where}: {what} track: corrupt frame at {float(pkt.pts * pkt.time_base):.3f} s "
                                     f"({e})") from None
            if not frames:
                raise RecordingError(f"{where}: {what} track: frame at {float(pkt.pts * pkt.time_base):.3f} s "
                                     "decodes to nothing (truncated?)")
            f = frames[0]
            if what == "DEPTH":
                return f.to_ndarray().astype(np.float32) * 0.001
            return f.to_ndarray(format="rgb24")
        return run

    try:
        for pkt in c.demux(color, depth):
            budget.message()
            if pkt.size == 0 or pkt.pts is None:
                continue
            t = float(pkt.pts * pkt.time_base)
            if pkt.stream.index == depth.index:
                budget.image(dw, dh, 2, "DEPTH")
                yield "depth", t, decode(depth, pkt, "DEPTH")
            else:
                budget.image(cw, ch, 4, "COLOR")
                yield "color", t, decode(color, pkt, "COLOR")
    except av.error.FFmpegError as e:
        raise RecordingError(f"{where}: corrupt or truncated Matroska data ({e})") from None
