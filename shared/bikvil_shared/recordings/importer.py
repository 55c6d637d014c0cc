"""A camera's recording → a demo bundle (docs/bundle.md): detect, read, pair, register, cut, write.

    res = import_recording("capture.mkv", "demo.zip", ImportOptions(task="pour", objects=[("cup", "cup")]))

Frames are streamed: colour/depth pairs are registered and written one at a time (colour and depth as PNG, so the
bundle holds exactly what the camera gave), every limit is checked as the recording is read. The task segment is
cut by ``start``/``end`` (seconds from the first colour image) or, when neither is given, found from motion
(:mod:`.segment`) and written into meta.json's ``segment``. meta.json also gets ``recording``: the source format,
its topics/tracks and every frame's time (s, from the first frame) from the tracks' timestamps.
"""
from __future__ import annotations

import re
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import Budget, Calibration, RecordingError, RecordingLimits, Source, pair_frames
from .detect import KIND_NAMES, RECORDING_KINDS, detect_bytes, detect_path
from .register import DepthRegistration
from .segment import MotionSegmenter, SegmentSettings

DEFAULT_FPS = 30.0  #: frame rate written for a one-frame recording (nothing to measure it from)


@dataclass
class ImportOptions:
    """What the recording itself does not say: the task, the objects it shows, the hands taking part, the cut."""

    task: str
    demo: str = ""                                   #: demo name; default: from the file name
    objects: list[tuple[str, str]] = field(default_factory=list)   #: (name, category), left to right
    hands: list[str] = field(default_factory=lambda: ["left_hand", "right_hand"])
    start: float | None = None                       #: seconds from the first colour image
    end: float | None = None
    color_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    limits: RecordingLimits = field(default_factory=RecordingLimits.from_env)
    segment: SegmentSettings = field(default_factory=SegmentSettings.from_env)


@dataclass
class ImportResult:
    path: Path
    kind: str
    n_frames: int
    segment: tuple[int, int]
    fps: float
    info: dict


def parse_objects(text: str, where: str = "objects") -> list[tuple[str, str]]:
    """``"cup:cup,kettle"`` → [("cup", "cup"), ("kettle", "kettle")] (category defaults to the name)."""
    out = []
    for part in [p.strip() for p in text.split(",") if p.strip()]:
        name, _, cat = part.partition(":")
        out.append((name.strip(), (cat or name).strip()))
    if not out:
        raise RecordingError(f"{where}: no objects given (name:category, comma separated)")
    return out


def _demo_name(filename: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(filename).stem)[:100].strip("._-")
    return stem or "recording"


def open_source(path: Path, kind: str, budget: Budget, where: str, o: ImportOptions) -> Source:
    """The reader for ``kind`` on a file/directory ``path``."""
    if kind == "mkv":
        from .mkv import read_mkv
        return read_mkv(path, budget, where)
    from .rosbag import open_reader, read_ros2
    if kind == "ros1":
        from .realsense import is_realsense, read_realsense
        r = open_reader(path, where)
        topics = {c.topic for c in r.connections}
        r.close()
        if not is_realsense(topics):
            raise RecordingError(f"{where}: a ROS 1 bag without RealSense streams (/device_0/sensor_*/Depth_0, "
                                 "Color_0); only realsense-viewer's layout is read from ROS 1 bags")
        return read_realsense(path, budget, where)
    if kind in ("mcap", "db3", "ros2-dir"):
        return read_ros2(path, budget, where, o.color_topic, o.depth_topic, o.info_topic)
    raise RecordingError(f"{where}: not a recording this importer reads ({KIND_NAMES.get(kind, kind)}; accepted: "
                         "Azure Kinect MKV, RealSense .bag, ROS 2 bag directory/zip (sqlite3 or MCAP), MCAP)")


class _Pipeline:
    """Registration and scaling of one recording's frames into the (scaled) colour camera."""

    def __init__(self, calib: Calibration, lim: RecordingLimits, where: str):
        self.where = where
        c = calib.color
        self.full = (c.width, c.height)
        self.scale = min(1.0, lim.max_width / c.width) if lim.max_width else 1.0
        self.cam = c.scaled(self.scale) if self.scale < 1.0 else c
        self.size = (self.cam.width, self.cam.height)
        self.reg = DepthRegistration(calib.depth_camera, self.cam, calib.R, calib.t) \
            if calib.depth_camera is not None else None

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import cv2
        (W, H), size = self.full, self.size
        if rgb.shape[:2] != (H, W):
            raise RecordingError(f"{self.where}: colour image is {rgb.shape[1]}×{rgb.shape[0]}, its calibration "
                                 f"says {W}×{H}")
        if size != (W, H):
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        if self.reg is not None:
            try:
                return rgb, self.reg(depth)
            except ValueError as e:
                raise RecordingError(f"{self.where}: depth: {e}") from None
        if depth.shape != (H, W):
            raise RecordingError(f"{self.where}: depth is {depth.shape[1]}×{depth.shape[0]} but colour is {W}×{H}: "
                                 "the depth is not registered to the colour camera (use the driver's aligned depth "
                                 "topic, e.g. aligned_depth_to_color)")
        if size != (W, H):
            depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
        return rgb, depth


def _window(o: ImportOptions, where: str) -> tuple[float, float] | None:
    if o.start is None and o.end is None:
        return None
    s, e = (o.start or 0.0), (o.end if o.end is not None else np.inf)
    if not (np.isfinite(s) and s >= 0 and e > s):
        raise RecordingError(f"{where}: empty segment: --start {s} --end {e} (need 0 <= start < end seconds)")
    return s, e


def import_path(path: Path, out: Path, o: ImportOptions, where: str | None = None,
                kind: str | None = None) -> ImportResult:
    """Import a recording file or ROS 2 bag directory at ``path`` into the bundle ``out`` (a .zip or directory)."""
    from ..bundle_write import BundleWriter
    from ..topics import check_name
    where = where or Path(path).name
    kind = kind or detect_path(path)
    if kind not in RECORDING_KINDS:
        raise RecordingError(f"{where}: not a recording ({KIND_NAMES.get(kind, kind)} content); accepted: Azure "
                             "Kinect MKV, RealSense .bag, ROS 2 bag (sqlite3 or MCAP), MCAP")
    if kind == "ros2-zip":
        with tempfile.TemporaryDirectory(prefix="bikvil-bag-") as tmp:
            bag = extract_bag_zip(Path(path).read_bytes(), Path(tmp), where, o.limits)
            return import_path(bag, out, o, where, "ros2-dir")
    try:
        check_name("task", o.task)
        demo = check_name("demo", o.demo or _demo_name(where))
        for n, c in o.objects:
            check_name("object", n), check_name("category", c)
    except ValueError as e:
        raise RecordingError(f"{where}: {e}") from None
    window = _window(o, where)
    budget = Budget(o.limits, where)
    src = open_source(Path(path), kind, budget, where, o)
    writer = None
    try:
        pipe = _Pipeline(src.calib, o.limits, where)
        seg = MotionSegmenter(o.segment)
        times: list[float] = []
        fmt = "zip" if str(out).endswith(".zip") else "dir"
        meta = {"task": o.task, "demo": demo, "fps": DEFAULT_FPS, "objects": [{"name": n, "category": c}
                                                                             for n, c in o.objects],
                "hands": list(o.hands)}
        for f in pair_frames(src.events, o.limits.pair_tolerance_s, budget, window, where):
            rgb, depth = pipe(f.rgb, f.depth)
            if writer is None:
                writer = BundleWriter(out, meta, pipe.cam.camera_json(0.001), fmt=fmt, rgb_video=False)
            writer.add(rgb, depth)
            seg.add(depth)
            times.append(f.t)
        if writer is None:
            raise RecordingError(f"{where}: empty segment: no colour/depth pair between {window[0]} s and "
                                 f"{window[1]} s" if window else f"{where}: empty segment: no frames")
        n = len(times)
        fps = (n - 1) / (times[-1] - times[0]) if n > 1 and times[-1] > times[0] else DEFAULT_FPS
        segment = (0, n) if window else seg.segment(fps)
        if segment is None:
            raise RecordingError(f"{where}: empty segment: nothing moves in the {n} frames (no moving hand "
                                 "found); give the task's time span with --start/--end")
        writer.meta.update(fps=round(fps, 6), segment=list(segment),
                           recording={**{k: v for k, v in src.info.items()}, "source": where,
                                      "frame_times_s": [round(t - times[0], 6) for t in times]})
        path_out = writer.close()
        writer = None
        return ImportResult(path_out, kind, n, segment, fps, dict(src.info))
    except BaseException:
        if writer is not None:
            writer.sink.close()
            _remove(writer.sink.path)
        raise
    finally:
        src.close()


def _remove(p: Path) -> None:
    if p.is_dir():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def extract_bag_zip(data: bytes, dest: Path, where: str, lim: RecordingLimits) -> Path:
    """Unpack a zipped ROS 2 bag directory safely into ``dest``; the directory holding metadata.yaml."""
    from ..bundle_store import _check_member_name
    try:
        zf = zipfile.ZipFile(__import__("io").BytesIO(data))
        infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise RecordingError(f"{where}: not a readable zip ({e})") from None
    total = sum(i.file_size for i in infos)
    if total > lim.max_decoded_bytes:
        raise RecordingError(f"{where}: unpacks to {total} bytes, more than max_decoded_bytes")
    meta = None
    for i in infos:
        problem = _check_member_name(i.filename)
        if problem:
            raise RecordingError(f"{where}: {i.filename}: member name {problem}")
        if i.is_dir():
            continue
        target = dest / i.filename
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            with zf.open(i) as fin, open(target, "wb") as fout:
                shutil.copyfileobj(fin, fout, 1 << 20)
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise RecordingError(f"{where}: {i.filename}: corrupt member ({e})") from None
        if i.filename.rsplit("/", 1)[-1] == "metadata.yaml":
            meta = target.parent
    if meta is None:
        raise RecordingError(f"{where}: a zip without metadata.yaml (not a ROS 2 bag directory)")
    return meta


def import_bytes(data: bytes, filename: str, o: ImportOptions) -> tuple[bytes, ImportResult]:
    """An uploaded recording → the bundle zip's bytes (the work happens in a temporary directory)."""
    kind = detect_bytes(data[:64], data)
    if kind not in RECORDING_KINDS:
        raise RecordingError(f"{filename}: not a recording")
    suffix = {"mkv": ".mkv", "ros1": ".bag", "mcap": ".mcap", "db3": ".db3", "ros2-zip": ".zip"}[kind]
    with tempfile.TemporaryDirectory(prefix="bikvil-import-") as tmp:
        src = Path(tmp) / f"upload{suffix}"
        src.write_bytes(data)
        res = import_path(src, Path(tmp) / "bundle.zip", o, filename, kind)
        return res.path.read_bytes(), res
