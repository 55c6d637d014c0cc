"""Recordings written by the tests with the cameras' own container libraries (rosbags, PyAV), from frames.

``frames`` is a list of (rgb (H, W, 3) uint8, depth (H, W) float32 metres, NaN/0 unknown); ``K`` the colour
camera's 3×3 intrinsics; depth is written registered (same camera) unless a writer says otherwise.
"""
from __future__ import annotations

import json
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np

from rosbags.typesys import Stores, get_typestore


def depth_mm(d: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        v = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0)
    return np.clip(v, 0, 65535).astype(np.uint16)


class _Msgs:
    """sensor_msgs builders for one typestore (ROS 1 Noetic or ROS 2 Humble field names)."""

    def __init__(self, store):
        self.ts = get_typestore(store)
        self.ros1 = store == Stores.ROS1_NOETIC
        T = self.ts.types
        self.Time, self.Header, self.Image = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], \
            T["sensor_msgs/msg/Image"]
        self.Info, self.Compressed = T["sensor_msgs/msg/CameraInfo"], T["sensor_msgs/msg/CompressedImage"]
        self.ROI = T["sensor_msgs/msg/RegionOfInterest"]

    def header(self, t: float, frame: str = "camera"):
        st = self.Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return self.Header(seq=0, stamp=st, frame_id=frame) if self.ros1 else self.Header(stamp=st, frame_id=frame)

    def image(self, t: float, arr: np.ndarray, encoding: str):
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        return self.Image(header=self.header(t), height=h, width=w, encoding=encoding, is_bigendian=0,
                          step=arr.strides[0], data=arr.view(np.uint8).ravel())

    def compressed(self, t: float, rgb: np.ndarray):
        import cv2
        ok, buf = cv2.imencode(".png", rgb[:, :, ::-1])
        return self.Compressed(header=self.header(t), format="png", data=buf.ravel())

    def info(self, t: float, K: np.ndarray, w: int, h: int, D=(0, 0, 0, 0, 0), model: str = "plumb_bob"):
        P = np.concatenate([K, np.zeros((3, 1))], 1).ravel()
        roi = self.ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        kw = dict(D=np.array(D, float), K=K.ravel().astype(float), R=np.eye(3).ravel(), P=P) if self.ros1 else \
            dict(d=np.array(D, float), k=K.ravel().astype(float), r=np.eye(3).ravel(), p=P)
        return self.Info(header=self.header(t), height=h, width=w, distortion_model=model, binning_x=0,
                         binning_y=0, roi=roi, **kw)

    def ser(self, msg, msgtype: str) -> bytes:
        return self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)


def write_ros2(path: Path, frames, K: np.ndarray, fps: float, storage: str = "sqlite3",
               color_topic: str = "/camera/color/image_raw",
               depth_topic: str = "/camera/aligned_depth_to_color/image_raw",
               info_topic: str = "/camera/color/camera_info", compressed: bool = False, depth_encoding: str = "16UC1",
               depth_offset_s: float = 0.0, extra_image_topics=(), with_info: bool = True, t0: float = 100.0) -> Path:
    """A ROS 2 bag directory (sqlite3 or MCAP storage) in a RealSense/Azure ROS driver's topic layout."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    m = _Msgs(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    IMG, CMP, INF = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo"
    with Writer(path, version=8, storage_plugin=plugin) as w:
        cc = w.add_connection(color_topic, CMP if compressed else IMG, typestore=m.ts)
        dc = w.add_connection(depth_topic, IMG, typestore=m.ts) if depth_topic else None
        ic = w.add_connection(info_topic, INF, typestore=m.ts) if with_info else None
        extra = [w.add_connection(t, IMG, typestore=m.ts) for t in extra_image_topics]
        h, wd = frames[0][0].shape[:2]
        for i, (rgb, depth) in enumerate(frames):
            t = t0 + i / fps
            ns = int(round(t * 1e9))
            if ic is not None:
                w.write(ic, ns, m.ser(m.info(t, K, wd, h), INF))
            cm = m.compressed(t, rgb) if compressed else m.image(t, rgb, "rgb8")
            w.write(cc, ns, m.ser(cm, CMP if compressed else IMG))
            for e in extra:
                w.write(e, ns, m.ser(m.image(t, rgb, "rgb8"), IMG))
            if dc is not None:
                td = t + depth_offset_s
                if depth_encoding == "32FC1":
                    dm = m.image(td, np.where(depth_mm(depth) > 0, depth_mm(depth) / 1000.0, np.nan).astype(np.float32),
                                 "32FC1")
                elif depth_encoding == "16UC1":
                    dm = m.image(td, depth_mm(depth), "16UC1")
                else:
                    dm = m.image(td, (depth_mm(depth) // 256).astype(np.uint8), depth_encoding)
                w.write(dc, int(round(td * 1e9)), m.ser(dm, IMG))
    return path


def mcap_file(bag_dir: Path) -> Path:
    """The single .mcap file of a ROS 2 MCAP bag directory (an MCAP file with ROS 2 messages)."""
    return next(Path(bag_dir).glob("*.mcap"))


def write_realsense(path: Path, frames, K: np.ndarray, fps: float, depth_scale: float = 0.001,
                    color_to_ref=(np.eye(3), np.zeros(3)), depth_K: np.ndarray | None = None, depth_frames=None,
                    with_scale: bool = True, with_info: bool = True, depth_encoding: str = "mono16",
                    t0: float = 50.0) -> Path:
    """A ROS 1 bag in realsense-viewer's layout: depth sensor 0 (reference stream), colour sensor 1."""
    from rosbags.rosbag1 import Writer
    m = _Msgs(Stores.ROS1_NOETIC)
    T = m.ts.types
    IMG, INF = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
    F32, TF = "std_msgs/msg/Float32", "geometry_msgs/msg/Transform"
    dep, col = "/device_0/sensor_0/Depth_0", "/device_0/sensor_1/Color_0"
    depth_frames = depth_frames if depth_frames is not None else [d for _, d in frames]
    depth_K = K if depth_K is None else depth_K
    with Writer(path) as w:
        c_units = w.add_connection("/device_0/sensor_0/option/Depth Units/value", F32, typestore=m.ts)
        c_dinfo = w.add_connection(f"{dep}/info/camera_info", INF, typestore=m.ts)
        c_cinfo = w.add_connection(f"{col}/info/camera_info", INF, typestore=m.ts)
        c_ctf = w.add_connection(f"{col}/tf/0", TF, typestore=m.ts)
        c_d = w.add_connection(f"{dep}/image/data", IMG, typestore=m.ts)
        c_c = w.add_connection(f"{col}/image/data", IMG, typestore=m.ts)
        ns0 = int(t0 * 1e9)
        if with_scale:
            w.write(c_units, ns0, m.ser(T[F32](data=depth_scale), F32))
        h, wd = frames[0][0].shape[:2]
        dh, dw = depth_frames[0].shape
        if with_info:
            w.write(c_dinfo, ns0, m.ser(m.info(t0, depth_K, dw, dh, model="Brown Conrady"), INF))
            w.write(c_cinfo, ns0, m.ser(m.info(t0, K, wd, h, model="Inverse Brown Conrady"), INF))
        R, t = color_to_ref
        q = _quat(R)
        tf = T[TF](translation=T["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                   rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        w.write(c_ctf, ns0, m.ser(tf, TF))
        for i, ((rgb, _), depth) in enumerate(zip(frames, depth_frames)):
            tt = t0 + i / fps
            ns = int(round(tt * 1e9))
            units = np.clip(np.round(np.nan_to_num(depth) / depth_scale), 0, 65535).astype(np.uint16)
            w.write(c_d, ns, m.ser(m.image(tt, units if depth_encoding == "mono16" else units.astype(np.float32),
                                           depth_encoding), IMG))
            w.write(c_c, ns, m.ser(m.image(tt, rgb, "rgb8"), IMG))
    return path


def _quat(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return float(x), float(y), float(z), float(w)


# --- Azure Kinect MKV ----------------------------------------------------------------------------------------

def k4a_calibration(Kc: np.ndarray, Kd: np.ndarray, R: np.ndarray, t: np.ndarray, color_h: int = 720,
                    depth_size=(640, 576), dist_c=None, dist_d=None) -> dict:
    """A k4a raw calibration JSON whose per-mode pinholes are Kc (colour, ``color_h`` mode) and Kd (depth),
    depth→colour extrinsics (R, t metres) — the inverse of k4a's mode formulas."""
    from bikvil_shared.recordings.mkv import COLOR_MODES, DEPTH_MODES

    def params(K, mode, dist):
        (bw, bh), (ox, oy) = mode
        k1, k2, p1, p2, k3, k4, k5, k6 = dist if dist is not None else [0.0] * 8
        return [(K[0, 2] + 0.5 + ox) / bw, (K[1, 2] + 0.5 + oy) / bh, K[0, 0] / bw, K[1, 1] / bh,
                k1, k2, k3, k4, k5, k6, 0, 0, p2, p1]
    cam = lambda purpose, p, Rm, tv: {"Intrinsics": {"ModelParameterCount": 14, "ModelParameters": p,  # noqa: E731
                                                     "ModelType": "CALIBRATION_LensDistortionModelBrownConrady"},
                                      "Purpose": purpose, "Rt": {"Rotation": list(np.ravel(Rm)),
                                                                 "Translation": list(tv)}}
    return {"CalibrationInformation": {"Cameras": [
        cam("CALIBRATION_CameraPurposeDepth", params(Kd, DEPTH_MODES[tuple(depth_size)], dist_d), np.eye(3),
            [0, 0, 0]),
        cam("CALIBRATION_CameraPurposePhotoVideo", params(Kc, COLOR_MODES[color_h], dist_c), R, t)]}}


def write_mkv(path: Path, colors, depths, times, calibration: dict | None, color_fmt: str = "bgra",
              depth_fmt: str = "gray16be", with_depth: bool = True, depth_times=None, fps: int = 20) -> Path:
    """An MKV in k4arecorder's track layout: COLOR (raw bgra / nv12 through PyAV's encoder, or MJPG packets),
    DEPTH (raw big-endian 16-bit millimetre packets, fourcc b16g: the real file's depth track as the template;
    ``depth_fmt="gray"`` writes 8-bit depth instead), ``calibration.json`` attached. ``times`` in seconds."""
    import av
    import cv2
    depth_times = times if depth_times is None else depth_times
    real = av.open(str(Path(__file__).resolve().parents[1] / "data" / "azure-kinect" / "recording.mkv"))
    c = av.open(str(path), "w", format="matroska", options={"allow_raw_vfw": "1"})
    tb = Fraction(1, 1_000_000)
    h, w = colors[0].shape[:2]
    if color_fmt == "mjpeg":
        cs = c.add_stream_from_template(real.streams.video[0])
    else:
        cs = c.add_stream("rawvideo", rate=fps)
        cs.width, cs.height, cs.pix_fmt = w, h, color_fmt
    cs.time_base = tb
    cs.metadata["title"] = "COLOR"
    ds = None
    if with_depth:
        dh, dw = depths[0].shape
        ds = c.add_stream("rawvideo", rate=fps)
        ds.width, ds.height, ds.pix_fmt = dw, dh, depth_fmt
        ds.time_base = tb
        ds.metadata["title"] = "DEPTH"
    if calibration is not None:
        c.add_attachment("calibration.json", "application/octet-stream", json.dumps(calibration).encode())

    def raw(stream, data: bytes, t: float):
        p = av.Packet(data)
        p.stream, p.time_base = stream, tb
        p.pts = p.dts = int(round(t * 1e6))
        c.mux(p)

    for i, rgb in enumerate(colors):
        if color_fmt == "mjpeg":
            ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            raw(cs, jpg.tobytes(), times[i])
        else:
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24").reformat(format=color_fmt)
            f.pts, f.time_base = int(round(times[i] * 1e6)), tb
            for p in cs.encode(f):
                c.mux(p)
        if ds is not None:
            mm = depth_mm(depths[i])
            df = av.VideoFrame.from_ndarray(mm, format="gray16le").reformat(format=depth_fmt) \
                if depth_fmt == "gray16be" else \
                av.VideoFrame.from_ndarray((mm // 256).astype(np.uint8), format="gray").reformat(format=depth_fmt)
            df.pts, df.time_base = int(round(depth_times[i] * 1e6)), tb
            for p in ds.encode(df):
                c.mux(p)
    for st in ((cs,) if color_fmt != "mjpeg" else ()) + ((ds,) if ds is not None else ()):
        for p in st.encode():
            c.mux(p)
    c.close()
    real.close()
    if with_depth and depth_fmt == "gray16be":
        # FFmpeg writes raw 16-bit video as a bottom-up BI_RGB bitmap header; k4arecorder writes fourcc b16g
        data = Path(path).read_bytes()
        dh, dw = depths[0].shape
        old = struct.pack("<IiiHHI", 40, dw, -dh, 1, 16, 0)
        assert data.count(old) == 1, "depth track header not found"
        Path(path).write_bytes(data.replace(old, struct.pack("<IiiHH", 40, dw, dh, 1, 16) + b"b16g"))
    return path
