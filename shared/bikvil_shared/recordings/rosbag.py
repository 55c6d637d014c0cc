"""ROS 2 bags (sqlite3 ``.db3`` or MCAP, as a directory with ``metadata.yaml`` or a single file) and MCAP files
with ROS 2 messages, read with rosbags (pure Python; no ROS installation).

Colour: ``sensor_msgs/msg/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) or ``sensor_msgs/msg/CompressedImage`` (JPEG,
PNG). Depth: ``sensor_msgs/msg/Image`` in 16UC1 / mono16 (millimetres) or 32FC1 (metres), registered to the
colour camera (the drivers' ``aligned_depth_to_color`` / ``depth_to_rgb`` topics) — same size as colour.
Intrinsics: ``sensor_msgs/msg/CameraInfo`` of the colour camera (K row-major, D in OpenCV order).

Topics are picked automatically when unambiguous: colour = the one image topic without "depth" in its name, depth
= the one image topic with "depth" (an "aligned" one preferred), camera info = the only one, else the one in the
colour topic's namespace; otherwise the error lists the candidates and asks for ``--color-topic`` /
``--depth-topic`` / ``--info-topic``. Times are the messages' ``header.stamp`` (the bag's receive time when 0).
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from .common import Budget, Calibration, Camera, RecordingError, Source

IMAGE = ("sensor_msgs/msg/Image", "sensor_msgs/Image")
COMPRESSED = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage")
INFO = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
#: colour encodings → (channels, channel order to RGB)
COLOR_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]),
                   "bgra8": (4, [2, 1, 0]), "mono8": (1, [0, 0, 0])}
#: depth encodings → (dtype, metres per unit); 16UC1/mono16 are millimetres by the ROS convention (REP 118)
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 0.001), "mono16": (np.uint16, 0.001), "32FC1": (np.float32, 1.0)}


def open_reader(path: Path, where: str):
    """An opened rosbags AnyReader of a ROS 1 bag, a ROS 2 bag directory, a .db3 or an .mcap file."""
    from rosbags.highlevel import AnyReader
    try:
        r = AnyReader([path])
        r.open()
    except Exception as e:  # rosbags raises its own errors and struct/sqlite errors on broken files
        raise RecordingError(f"{where}: not a readable bag ({type(e).__name__}: {e}; truncated or corrupt?)") from None
    return r


@contextmanager
def closed_on_error(r, where: str, what: str):
    """Close the reader ``r`` when the block raises; anything but a RecordingError becomes one (unreadable)."""
    try:
        yield
    except RecordingError:
        r.close()
        raise
    except Exception as e:  # rosbags, struct, sqlite and zstd errors of broken files
        r.close()
        raise RecordingError(f"{where}: unreadable {what} ({type(e).__name__}: {e})") from None


def stamp(msg, fallback_ns: int) -> float:
    """Seconds of ``msg.header.stamp``; the bag's receive time when the stamp is 0."""
    st = getattr(getattr(msg, "header", None), "stamp", None)
    if st is not None and (st.sec or st.nanosec):
        return st.sec + st.nanosec * 1e-9
    return fallback_ns * 1e-9


def image_size(msg) -> tuple[int, int]:
    return int(msg.width), int(msg.height)


def decode_color(msg, compressed: bool, where: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an Image or CompressedImage message."""
    import cv2
    if compressed:
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise RecordingError(f"{where}: compressed colour image ({msg.format!r}) cannot be decoded")
        return img[:, :, ::-1].copy()
    enc = msg.encoding
    if enc not in COLOR_ENCODINGS:
        raise RecordingError(f"{where}: colour encoding {enc!r} is not supported (need one of "
                             f"{', '.join(COLOR_ENCODINGS)} or a CompressedImage)")
    ch, order = COLOR_ENCODINGS[enc]
    a = _rows(msg, np.uint8, ch, where)
    return np.ascontiguousarray(a[:, :, order])


def _rows(msg, dtype, ch: int, where: str) -> np.ndarray:
    w, h, step = int(msg.width), int(msg.height), int(msg.step)
    item = np.dtype(dtype).itemsize
    raw = np.frombuffer(bytes(msg.data), np.uint8)
    if step < w * ch * item or raw.size < step * h:
        raise RecordingError(f"{where}: image data has {raw.size} bytes, {w}×{h} {msg.encoding} needs {step * h} "
                             "(truncated message?)")
    rows = raw[:step * h].reshape(h, step)[:, :w * ch * item]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    return rows.copy().view(dt).reshape(h, w, ch).astype(dtype) if ch > 1 else \
        rows.copy().view(dt).reshape(h, w, 1).astype(dtype)


def decode_depth(msg, where: str, scale: float | None = None) -> np.ndarray:
    """(H, W) float32 metres from a 16UC1 / mono16 / 32FC1 Image (``scale`` overrides metres per unit)."""
    enc = msg.encoding
    if enc not in DEPTH_ENCODINGS:
        raise RecordingError(f"{where}: depth encoding {enc!r} is not supported (need 16UC1 / mono16 millimetres "
                             "or 32FC1 metres)")
    dtype, unit = DEPTH_ENCODINGS[enc]
    d = _rows(msg, dtype, 1, where)[:, :, 0].astype(np.float32) * np.float32(scale if scale else unit)
    d[~np.isfinite(d)] = 0
    return d


def camera_from_info(msg, where: str) -> Camera:
    """A camera from a CameraInfo message (K row-major; D in OpenCV order; Brown–Conrady / plumb_bob / rational)."""
    K = np.asarray(msg.k if hasattr(msg, "k") else msg.K, np.float64).reshape(3, 3)
    D = np.asarray(msg.d if hasattr(msg, "d") else msg.D, np.float64)
    model = str(msg.distortion_model).lower().replace(" ", "_")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise RecordingError(f"{where}: camera info has no intrinsics (K = {K.ravel().tolist()})")
    if D.size and np.any(D != 0) and model not in ("plumb_bob", "rational_polynomial", "brown_conrady",
                                                   "modified_brown_conrady"):
        raise RecordingError(f"{where}: distortion model {msg.distortion_model!r} with non-zero coefficients is "
                             "not supported (plumb_bob, rational_polynomial, Brown Conrady)")
    return Camera(K, D[:8] if np.any(D != 0) else np.zeros(0), int(msg.width), int(msg.height))


def _pick(cands: list[str], what: str, flag: str, prefer: str | None, where: str) -> str:
    if len(cands) == 1:
        return cands[0]
    if prefer:
        pref = [c for c in cands if prefer in c]
        if len(pref) == 1:
            return pref[0]
    if not cands:
        raise RecordingError(f"{where}: no {what} topic in the bag")
    raise RecordingError(f"{where}: several {what} topics ({', '.join(sorted(cands))}); name one with {flag}")


def pick_topics(topics: dict[str, str], where: str, color: str | None = None, depth: str | None = None,
                info: str | None = None) -> tuple[str, str, str]:
    """(colour, depth, camera info) topics from {topic: msgtype}; named ones are checked, the rest picked."""
    images = [t for t, m in topics.items() if m in IMAGE + COMPRESSED]
    infos = [t for t, m in topics.items() if m in INFO]
    for name, flag in ((color, "--color-topic"), (depth, "--depth-topic"), (info, "--info-topic")):
        if name and name not in topics:
            raise RecordingError(f"{where}: {flag} {name}: no such topic (topics: {', '.join(sorted(topics))})")
    if not any("depth" in t.lower() for t in images) and not depth:
        raise RecordingError(f"{where}: no depth stream (no image topic with 'depth' in its name; name one with "
                             "--depth-topic)")
    depth = depth or _pick([t for t in images if "depth" in t.lower() and topics[t] in IMAGE], "depth image",
                           "--depth-topic", "aligned", where)
    color = color or _pick([t for t in images if "depth" not in t.lower()], "colour image", "--color-topic",
                           None, where)
    if not info:
        if not infos:
            raise RecordingError(f"{where}: no calibration (no sensor_msgs/CameraInfo topic)")
        ns = color.rsplit("/", 1)[0] + "/"
        near = [t for t in infos if t.startswith(ns)] if len(infos) > 1 else infos
        info = _pick(near or infos, "camera info", "--info-topic", None, where)
    return color, depth, info


def read_ros2(path: Path, budget: Budget, where: str, color_topic: str | None = None,
              depth_topic: str | None = None, info_topic: str | None = None) -> Source:
    """Open a ROS 2 bag / MCAP file: colour camera from CameraInfo, events of the colour and depth topics."""
    r = open_reader(path, where)
    with closed_on_error(r, where, "bag"):
        topics = {c.topic: c.msgtype for c in r.connections}
        ct, dt, it = pick_topics(topics, where, color_topic, depth_topic, info_topic)
        cam = None
        for conn, ts, raw in r.messages(connections=[c for c in r.connections if c.topic == it]):
            cam = camera_from_info(r.deserialize(raw, conn.msgtype), f"{where}: {it}")
            break
        if cam is None:
            raise RecordingError(f"{where}: no calibration ({it} has no message)")
        info = {"format": "ros2", "color_topic": ct, "depth_topic": dt, "info_topic": it}
    return Source(Calibration(cam), _events(r, ct, dt, budget, where, None), info, r.close)


def _events(r, ct: str, dt: str, budget: Budget, where: str, depth_scale: float | None) -> Iterator:
    conns = [c for c in r.connections if c.topic in (ct, dt)]
    try:
        for conn, ts, raw in r.messages(connections=conns):
            budget.message()
            msg = r.deserialize(raw, conn.msgtype)
            t = stamp(msg, ts)
            w = f"{where}: {conn.topic} at {t:.3f} s"
            if conn.topic == dt:
                budget.image(*image_size(msg), 4, conn.topic)
                yield "depth", t, (lambda m=msg, w=w: decode_depth(m, w, depth_scale))
            else:
                compressed = conn.msgtype in COMPRESSED
                if not compressed:
                    budget.image(*image_size(msg), 3, conn.topic)
                yield "color", t, (lambda m=msg, w=w, c=compressed: _checked_color(m, c, w, budget))
    except RecordingError:
        raise
    except Exception as e:
        raise RecordingError(f"{where}: corrupt or truncated bag ({type(e).__name__}: {e})") from None


def compressed_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR or a JPEG's start-of-frame marker, without decoding; None if unknown."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data) and data[i] == 0xFF:
            marker, seg = data[i + 1], int.from_bytes(data[i + 2:i + 4], "big")
            if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7], "big")
            i += 2 + seg
    return None


def _checked_color(msg, compressed: bool, where: str, budget: Budget) -> np.ndarray:
    """Decode a colour message; a compressed one's size is checked against the limits before decoding."""
    if compressed:
        size = compressed_size(bytes(msg.data[:1 << 16]))
        if size is None:
            raise RecordingError(f"{where}: compressed colour image is neither PNG nor JPEG (format {msg.format!r})")
        budget.image(size[0], size[1], 3, where)
    return decode_color(msg, compressed, where)
