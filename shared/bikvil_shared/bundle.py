"""The demo bundle: what a user uploads (a zip or a directory) — see docs/bundle.md for the format.

``open_bundle(path_or_bytes)`` validates ``meta.json``, ``camera.json`` (or ``stereo.json``), ``hands.npz`` and the
frame counts and first frame of every stream up front, then reads frames lazily::

    with open_bundle("demo_000.zip") as b:
        for i, rgb, depth, mask in b.frames(*b.meta.segment):
            ...   # rgb (H, W, 3) uint8, depth (H, W) float32 metres (NaN = unknown), mask (H, W) uint8 or None

Every problem raises :class:`BundleError` naming the bundle, the file inside it and what is wrong.
"""
from __future__ import annotations

import io
import itertools
import json
import math
import os
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from .bundle_frames import PngFrames, StereoDepth, StereoSettings, frames_of
from .bundle_store import BundleError, BundleLimits, Store, open_store
from .camera import PinholeCamera
from .topics import check_name

__all__ = ["BundleError", "BundleLimits", "StereoSettings", "BundleMeta", "CameraIntrinsics", "Bundle",
           "open_bundle", "HAND_NAMES", "RGB_VIDEO_EXTS", "DEPTH_VIDEO_EXTS"]

HAND_NAMES = ("left_hand", "right_hand")
RGB_VIDEO_EXTS = ("mp4", "mkv", "mov", "avi")
DEPTH_VIDEO_EXTS = ("mkv",)
#: |hand keypoint coordinate| beyond this many metres is rejected as a unit error
MAX_ABS_METRES = 50.0


@dataclass(frozen=True)
class BundleMeta:
    """``meta.json``: task, demo id, fps, objects (name, category), segment [start, end) and the hands present."""

    task: str
    demo: str
    fps: float
    objects: list[tuple[str, str]]
    segment: tuple[int, int]
    hands: list[str]

    @property
    def categories(self) -> dict[str, str]:
        return dict(self.objects)


#: pinhole intrinsics of the (left, rectified) colour camera; depth pixels × ``depth_scale`` = metres
CameraIntrinsics = PinholeCamera


def _json(store: Store, name: str) -> dict:
    try:
        data = json.loads(store.read(name).decode("utf-8"))
    except UnicodeDecodeError:
        raise BundleError(f"{store.label}: {name}: not UTF-8 text") from None
    except json.JSONDecodeError as e:
        raise BundleError(f"{store.label}: {name}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") \
            from None
    if not isinstance(data, dict):
        raise BundleError(f"{store.label}: {name}: must hold a JSON object, got {type(data).__name__}")
    return data


class _Fields:
    """Typed access to a JSON object's keys with errors naming file and key."""

    def __init__(self, store: Store, file: str, data: dict, where: str = ""):
        self.label, self.file, self.data, self.where = store.label, file, data, where

    def fail(self, key: str, problem: str):
        raise BundleError(f"{self.label}: {self.file}: key '{self.where}{key}' {problem}")

    def get(self, key: str, kind, required: bool = True, default=None):
        if key not in self.data:
            if required:
                self.fail(key, "is missing")
            return default
        v = self.data[key]
        if kind is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        elif kind is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, kind)
        if not ok:
            what = {float: "a number", int: "an integer", str: "a string", list: "a list", dict: "an object"}
            self.fail(key, f"must be {what.get(kind, kind)}, got {type(v).__name__} {v!r:.60}")
        return float(v) if kind is float else v

    def positive(self, key: str, kind=float, required: bool = True, default=None):
        v = self.get(key, kind, required, default)
        if v is not None and v <= 0:
            self.fail(key, f"must be positive, got {v}")
        return v


def _parse_meta(store: Store, limits: BundleLimits) -> tuple[BundleMeta, tuple[int, int] | None]:
    if not store.exists("meta.json"):
        raise BundleError(f"{store.label}: meta.json: missing (every bundle needs meta.json at its root)")
    f = _Fields(store, "meta.json", _json(store, "meta.json"))
    names = {}
    for key in ("task", "demo"):
        try:
            names[key] = check_name(key, f.get(key, str))
        except ValueError as e:
            f.fail(key, str(e))
    fps = f.positive("fps")
    objs = f.get("objects", list)
    if len(objs) > limits.max_objects:
        f.fail("objects", f"has {len(objs)} entries, more than max_objects={limits.max_objects}")
    objects: list[tuple[str, str]] = []
    for i, o in enumerate(objs):
        if not isinstance(o, dict):
            f.fail(f"objects[{i}]", f"must be an object with name and category, got {type(o).__name__}")
        fo = _Fields(store, "meta.json", o, f"objects[{i}].")
        name, cat = fo.get("name", str), fo.get("category", str)
        try:
            check_name("object", name), check_name("category", cat)
        except ValueError as e:
            fo.fail("name", str(e))
        if name in dict(objects):
            fo.fail("name", f"repeats object {name!r}")
        objects.append((name, cat))
    hands = f.get("hands", list, required=False, default=[])
    for h in hands:
        if h not in HAND_NAMES:
            f.fail("hands", f"lists {h!r}; allowed are {list(HAND_NAMES)}")
    seg = f.get("segment", list, required=False)
    if seg is not None:
        if len(seg) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in seg):
            f.fail("segment", f"must be [start, end] integer frame numbers, got {seg!r:.60}")
        seg = (seg[0], seg[1])
    meta = BundleMeta(names["task"], names["demo"], fps, objects, seg or (0, 0), list(dict.fromkeys(hands)))
    return meta, seg


def _intrinsics(f: _Fields) -> tuple[float, float, float, float, int, int]:
    return (f.positive("fx"), f.positive("fy"), f.get("cx", float), f.get("cy", float),
            f.positive("width", int), f.positive("height", int))


def _parse_stereo(store: Store, settings: StereoSettings) -> tuple[StereoDepth, CameraIntrinsics]:
    data = _json(store, "stereo.json")
    f = _Fields(store, "stereo.json", data)
    cams = []
    for side in ("left", "right"):
        sub = f.get(side, dict)
        fs = _Fields(store, "stereo.json", sub, f"{side}.")
        fx, fy, cx, cy, w, h = _intrinsics(fs)
        dist = np.asarray(fs.get("dist", list, required=False, default=[0.0] * 5), float)
        if dist.ndim != 1 or dist.size not in (4, 5, 8, 12, 14):
            fs.fail("dist", "must be 4, 5, 8, 12 or 14 distortion coefficients")
        cams.append((np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), dist, (w, h)))
    if cams[0][2] != cams[1][2]:
        f.fail("right.width", f"right image size {cams[1][2]} differs from left {cams[0][2]}")
    if "baseline" in data:
        R, T = np.eye(3), np.array([-f.positive("baseline"), 0.0, 0.0])
    else:
        try:
            R = np.asarray(f.get("R", list), float).reshape(3, 3)
            T = np.asarray(f.get("T", list), float).reshape(3)
        except (ValueError, TypeError):
            f.fail("R", "and 'T' must be a 3×3 rotation and a 3-vector (or give 'baseline' in metres)")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4):
            f.fail("R", "is not a rotation matrix")
    if sgbm_nd := settings.num_disparities % 16:
        raise BundleError(f"StereoSettings.num_disparities must be a multiple of 16 (remainder {sgbm_nd})")
    sd = StereoDepth(cams[0][0], cams[0][1], cams[1][0], cams[1][1], R, T, cams[0][2], settings)
    w, h = cams[0][2]
    K = sd.K
    return sd, CameraIntrinsics(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2], 1.0)


class Bundle:
    """An opened, validated demo bundle (see the module docstring); use as a context manager or call close()."""

    def __init__(self, store: Store, limits: BundleLimits, stereo_settings: StereoSettings):
        self.store, self.label = store, store.label
        self.meta, seg = _parse_meta(store, limits)
        self.stereo: StereoDepth | None = None
        if store.exists("stereo.json"):
            self.stereo, self.camera = _parse_stereo(store, stereo_settings)
            self._left = self._sequence("left", "rgb", required=True)
            self._right = self._sequence("right", "rgb", required=True)
            self._match_counts([("left", self._left), ("right", self._right)])
            self.rgb = self._left
            self.depth = None
        else:
            if not store.exists("camera.json"):
                raise BundleError(f"{self.label}: camera.json: missing (needed for intrinsics and depth_scale; "
                                  "stereo bundles give stereo.json instead)")
            f = _Fields(store, "camera.json", _json(store, "camera.json"))
            fx, fy, cx, cy, w, h = _intrinsics(f)
            self.camera = CameraIntrinsics(w, h, fx, fy, cx, cy, depth_scale=f.positive("depth_scale"))
            if store.exists("depth.mp4"):
                raise BundleError(f"{self.label}: depth.mp4: depth must be 16-bit: give depth.mkv (FFV1 "
                                  "gray16le) or depth/000000.png 16-bit PNGs")
            self.rgb = self._sequence("rgb", "rgb", required=True)
            self.depth = self._sequence("depth", "depth", required=True)
        self.masks = self._sequence("masks", "mask", required=False)
        seqs = [("rgb", self.rgb)] + ([("depth", self.depth)] if self.depth else []) + \
               ([("masks", self.masks)] if self.masks else [])
        self.n_frames = self._match_counts(seqs)
        if self.n_frames > limits.max_frames:
            raise BundleError(f"{self.label}: {self.n_frames} frames, more than max_frames={limits.max_frames}")
        start, end = seg if seg is not None else (0, self.n_frames)
        if not 0 <= start < end <= self.n_frames:
            raise BundleError(f"{self.label}: meta.json: key 'segment' [{start}, {end}) is outside the "
                              f"{self.n_frames} frames (need 0 <= start < end <= {self.n_frames})")
        self.meta = BundleMeta(self.meta.task, self.meta.demo, self.meta.fps, self.meta.objects, (start, end),
                               self.meta.hands)
        self.hands = self._hands() if store.exists("hands.npz") else {}
        next(self.frames(0, 1))  # decode and check the first frame of every stream now

    def _sequence(self, base: str, kind: str, required: bool):
        exts = DEPTH_VIDEO_EXTS if kind == "depth" else RGB_VIDEO_EXTS if kind == "rgb" else ()
        videos = [f"{base}.{e}" for e in exts if self.store.exists(f"{base}.{e}")]
        if videos and self.store.listdir(base):
            raise BundleError(f"{self.label}: both {videos[0]} and {base}/ are present; keep only one")
        seq = frames_of(self.store, base, kind, exts)
        if seq is None and required:
            alt = " or ".join(f"{base}.{e}" for e in exts[:1])
            raise BundleError(f"{self.label}: {base}: missing ({alt + ' or ' if alt else ''}"
                              f"{base}/000000.png ...)")
        return seq

    def _match_counts(self, seqs) -> int:
        counts = {name: s.count for name, s in seqs}
        if len(set(counts.values())) != 1:
            detail = ", ".join(f"{k} {v}" for k, v in counts.items())
            raise BundleError(f"{self.label}: frame counts differ ({detail}); every stream needs one image per "
                              "frame")
        return next(iter(counts.values()))

    def _hands(self) -> dict[str, np.ndarray]:
        where = f"{self.label}: hands.npz"
        try:
            with np.load(io.BytesIO(self.store.read("hands.npz")), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except BundleError:
            raise
        except Exception as e:  # noqa: BLE001 - numpy raises many kinds for broken files
            raise BundleError(f"{where}: not a readable .npz ({type(e).__name__}: {e})") from None
        out = {}
        for k, a in arrays.items():
            if k not in HAND_NAMES:
                raise BundleError(f"{where}: key {k!r} unknown; allowed are {list(HAND_NAMES)}")
            if a.dtype.kind not in "fiu" or a.shape != (self.n_frames, 21, 3):
                raise BundleError(f"{where}: key {k!r} must be numeric ({self.n_frames}, 21, 3) metres, got "
                                  f"{a.dtype} {a.shape}")
            a = a.astype(np.float32)
            if np.isinf(a).any() or (np.abs(np.nan_to_num(a)) > MAX_ABS_METRES).any():
                raise BundleError(f"{where}: key {k!r} has infinite values or values beyond {MAX_ABS_METRES} m "
                                  "(millimetres instead of metres?)")
            out[k] = a
        return out

    # -- frames -------------------------------------------------------------------------------------------------
    def _check_image(self, name: str, img: np.ndarray, kind: str) -> np.ndarray:
        W, H = self.camera.width, self.camera.height
        if img.shape[:2] != (H, W):
            raise BundleError(f"{self.label}: {name}: image is {img.shape[1]}×{img.shape[0]}, camera says {W}×{H}")
        if kind == "depth":
            if img.ndim != 2 or img.dtype != np.uint16:
                raise BundleError(f"{self.label}: {name}: depth must be 16-bit single-channel (millimetres × "
                                  f"depth_scale), got {img.dtype} with {1 if img.ndim == 2 else img.shape[2]} "
                                  "channel(s)")
            d = img.astype(np.float32) * np.float32(self.camera.depth_scale)
            d[img == 0] = np.nan
            return d
        if kind == "mask":
            if img.ndim != 2 or img.dtype != np.uint8:
                raise BundleError(f"{self.label}: {name}: masks must be 8-bit single-channel object ids")
            top = int(img.max())
            if top > len(self.meta.objects):
                raise BundleError(f"{self.label}: {name}: object id {top} unknown (meta.json lists "
                                  f"{len(self.meta.objects)} objects; ids are 0 = background, i = objects[i-1])")
            return img
        if img.dtype != np.uint8:
            raise BundleError(f"{self.label}: {name}: colour images must be 8-bit, got {img.dtype}")
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        elif img.shape[2] == 4:
            img = img[:, :, :3]
        return img

    def _coded(self, seq, kind: str, idx: range):
        """(checked image, the file's bytes when they hold exactly that image as the bus carries it — a PNG of
        8-bit RGB colour (3 channels), of depth in millimetres (depth_scale 0.001), or a mask — else None)."""
        if not isinstance(seq, PngFrames):
            for name, img in seq.iter(idx.start, idx.stop, idx.step):
                yield self._check_image(name, img, kind), None
            return
        for i in idx:
            name, data, img = seq.read_png(i)
            same = {"rgb": img.ndim == 3 and img.shape[2] == 3, "depth": self.camera.depth_scale == 0.001}
            if kind == "rgb" and img.ndim == 3:
                img = np.ascontiguousarray(img[:, :, 2::-1] if img.shape[2] >= 3 else img)
            yield self._check_image(name, img, kind), (data if same.get(kind, True) else None)

    def png_frames(self, start: int | None = None, stop: int | None = None, step: int = 1
                   ) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray | None, tuple | None]]:
        """As :meth:`frames`, each with the frame's files ``(rgb, depth, mask or None)`` as stored when they hold
        the very images yielded (PNG folders, 8-bit RGB colour, depth in mm), else None: a frame decoded and
        checked need not be encoded again to travel (ingest)."""
        start = 0 if start is None else start
        stop = self.n_frames if stop is None else stop
        if not (isinstance(step, int) and step > 0 and 0 <= start <= stop <= self.n_frames):
            raise BundleError(f"{self.label}: frames({start}, {stop}, {step}) outside 0..{self.n_frames} "
                              "(step must be a positive integer)")
        idx = range(start, stop, step)
        masks = self._coded(self.masks, "mask", idx) if self.masks else itertools.repeat((None, None))
        if self.stereo is not None:
            left, right = self._coded(self._left, "rgb", idx), self._coded(self._right, "rgb", idx)
            for i, (l_img, _), (r_img, _), (m, _) in zip(idx, left, right, masks):
                rgb, depth = self.stereo.compute(l_img, r_img)
                yield i, rgb, depth, m, None
            return
        rgb, depth = self._coded(self.rgb, "rgb", idx), self._coded(self.depth, "depth", idx)
        for i, (c, cb), (d, db), (m, mb) in zip(idx, rgb, depth, masks):
            stored = cb is not None and db is not None and (m is None or mb is not None)
            yield i, c, d, m, ((cb, db, mb) if stored else None)

    def frames(self, start: int | None = None, stop: int | None = None, step: int = 1
               ) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]]:
        """Yield ``(index, rgb HxWx3 uint8, depth HxW float32 metres (NaN unknown), mask HxW uint8 or None)``."""
        for i, rgb, depth, mask, _stored in self.png_frames(start, stop, step):
            yield i, rgb, depth, mask

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> "Bundle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"Bundle({self.label!r}, task={self.meta.task!r}, demo={self.meta.demo!r}, "
                f"frames={self.n_frames}, segment={self.meta.segment}, stereo={self.stereo is not None})")


def open_bundle(source: str | os.PathLike | bytes, limits: BundleLimits = BundleLimits(),
                stereo: StereoSettings = StereoSettings()) -> Bundle:
    """Open and validate a demo bundle: a directory, a ``.zip`` path, or the zip's bytes (an upload)."""
    store = open_store(source, limits)
    try:
        return Bundle(store, limits, stereo)
    except BaseException:
        store.close()
        raise
