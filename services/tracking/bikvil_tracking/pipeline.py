"""The tracking core: a demo's frames in, per-object 3-D candidate point trajectories out (no I/O).

Per object:
1. mask from RGB-D alone: table plane + 3-D clusters in frame 0 (:mod:`.masks`), hands removed, then moved by
   the object's rigid motion (:mod:`.propagate`); the bundle's masks only when ``mask_source`` = "bundle";
2. candidate points in frame 0 (:mod:`.don.points`):
   a. the category's DON model knows the canonical point set (synthetic training) → each canonical point's
      descriptor is matched inside the mask; canonical = the model's points;
   b. an earlier demo of the task fixed the canonical points (``refs``) → its descriptors are matched (without a
      DON model: its points are registered to this demo's depth, a weaker geometric fallback, :mod:`.register`);
   c. otherwise (first demo): P points by farthest-point sampling inside the mask, lifted to 3-D = canonical;
      their descriptors (when a model exists) become the reference for later demos; that first demo tracked again
      (frames re-sent after a restart) is sampled the same way again, so its tracks are the same;
3. tracked through the video by optical flow (:mod:`.flow`), lifted to 3-D (:mod:`.lift`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from bikvil_proto.common import Header, NDArray
from bikvil_proto.perception import ObjectTracks

from .don.model import DonModel
from .don.points import descriptors_at, match_in_mask, sample_candidates
from .flow import FlowBackend, PairFlows, make_backend, track_points
from .frames import DemoFrames, check_frames
from .lift import backproject, lift_tracks, window_depth
from .masks import MaskError, segment_demo, table_normal
from .propagate import propagate_demo
from .register import instance_scale, register
from .settings import TrackingSettings
from .workres import ReducedFlows, expand_ids, reduce_K, reduce_depth, reduce_rgb, scale_factor

Progress = Callable[[str, float, float], None]


class TrackingError(ValueError):
    """The demo cannot be tracked; the message names the demo and object."""


@dataclass
class CanonicalRef:
    """What the first demo of a task fixed for one object: canonical points (P, 3) and their descriptors (P, D)."""

    object: str
    category: str
    canonical: np.ndarray
    descriptors: np.ndarray | None
    source: str  # "<task>/<demo>" that fixed it
    up: np.ndarray | None = None  # (3,) table normal in that demo's camera frame (None: not seen)


@dataclass
class DemoResult:
    tracks: ObjectTracks
    uv: dict[str, np.ndarray]        # (T, P, 2) tracked pixels
    masks: np.ndarray                # (T, H, W) uint8 object ids used
    new_refs: dict[str, CanonicalRef]
    #: wall-clock seconds per stage: ``masks`` (segmentation and propagation, its flows aside), ``points``
    #: (candidate points: DON matching / registration), ``flow`` (every optical-flow pair, masks' and points'),
    #: ``track`` (following the points, its flows aside), ``lift`` (to 3-D)
    timings: dict[str, float] = field(default_factory=dict)


def object_masks(f: DemoFrames, s: TrackingSettings, flows: PairFlows | None = None,
                 progress: Callable[[int, int], None] | None = None, hands: dict[str, np.ndarray] | None = None,
                 decided: dict[str, list[bool]] | None = None,
                 on_frame0: Callable[[np.ndarray], None] | None = None) -> tuple[np.ndarray, dict[str, list] | None]:
    """(T, H, W) uint8 object ids from RGB-D alone: found in frame 0 and propagated by each object's rigid
    motion (``mask_source`` "propagate", :mod:`.propagate`), or re-clustered every frame ("cluster"); the
    bundle's own masks only with "bundle" (for comparison; no default path uses them). Also per object the
    propagation's poses (frame 0 → t; None for the other sources). The propagation runs at ``work_width``
    (:mod:`.workres`) when the frames are at least twice as wide. ``hands``: handpose keypoints of the same
    frames (name → (T, 21, 3) camera frame, m), the propagation's held-object prior (:mod:`.held`); ``decided``
    filled as by :func:`.propagate.propagate_demo`; ``on_frame0`` gets frame 0's (H, W) ids as soon as they are
    final (before the other frames with "propagate", after them otherwise)."""
    src = s.masks.mask_source
    if (src == "bundle" and f.masks is not None) or src == "cluster":
        ids = f.masks if src == "bundle" else segment_demo(f.depth, f.K, f.objects, s.masks, f.rgb)
        if on_frame0 is not None:
            on_frame0(ids[0])
        return ids, None
    flows = flows or PairFlows(f.rgb, make_backend(s.flow))
    k = scale_factor(f.camera.width, s.masks.work_width)
    if k == 1:
        return propagate_demo(f.rgb, f.depth, f.K, f.objects, s.masks, s.lift, flows, progress, f.fps, hands,
                              decided, on_frame0)
    depth = reduce_depth(f.depth, k)
    small = ReducedFlows(flows, k, *depth.shape[1:])
    full0 = None if on_frame0 is None else \
        (lambda ids0: on_frame0(expand_ids(ids0[None], k, *f.depth.shape[1:])[0]))
    ids, poses = propagate_demo(reduce_rgb(f.rgb, k), depth, reduce_K(f.K, k), f.objects, s.masks, s.lift, small,
                                progress, f.fps, hands, decided, full0)
    return expand_ids(ids, k, *f.depth.shape[1:]), poses


def frame0_up(f: DemoFrames, ids0: np.ndarray, s: TrackingSettings) -> np.ndarray | None:
    """The table normal in frame 0, fitted where no object is (None when the table is not seen)."""
    try:
        return table_normal(f.depth[0], f.K, ids0 == 0, s.masks)
    except MaskError:
        return None


def geometric_match(f: DemoFrames, mask0: np.ndarray, ref: CanonicalRef, s: TrackingSettings,
                    up: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fallback without descriptors: the first demo's canonical points, scaled to this demo's instance
    (:func:`.register.instance_scale`), registered onto this demo's masked depth in frame 0
    (:func:`.register.register`: turned on the table when the object has an axis, then trimmed ICP; ``up``:
    this frame's table normal). Returns (P, 2) pixels: each point takes the pixel of its nearest
    surface point, NaN when that is farther than ``fallback_max_m`` (hidden in this view); and (P, 3) the
    registered positions R·x + t of those hidden points (NaN for the others), so that they can follow the
    object's rigid motion instead of being lost."""
    v, u = np.nonzero(mask0 & (f.depth[0] > s.lift.min_depth_m))
    uv = np.full((len(ref.canonical), 2), np.nan, np.float32)
    hidden = np.full((len(ref.canonical), 3), np.nan)
    if len(v) < 3:
        return uv, hidden
    cloud = backproject(np.stack([u, v], 1).astype(np.float64), f.depth[0][v, u].astype(np.float64), f.K)
    src = ref.canonical.astype(np.float64)
    fin = np.isfinite(src).all(axis=1)
    if fin.sum() < 3:
        return uv, hidden
    c = src[fin].mean(axis=0)
    S = instance_scale(src[fin], ref.up, cloud, up, s.don.fallback_scale_range, s.don.fallback_scale_dead_band)
    src = c + (np.where(fin[:, None], src, c) - c) @ S.T                     # scaled to this demo's instance
    R, t = register(src[fin], ref.up, cloud, up, s.lift, s.don)
    moved = src @ R.T + t
    d, j = cKDTree(cloud).query(moved)
    ok = fin & (d <= s.don.fallback_max_m)
    uv[ok, 0], uv[ok, 1] = u[j[ok]], v[j[ok]]
    hidden[fin & ~ok] = moved[fin & ~ok]
    return uv, hidden


def frame_descriptors(model: DonModel, f: DemoFrames, mask0: np.ndarray) -> np.ndarray:
    """(H, W, D) descriptors of frame 0 (a cropping model sees the object's mask square with its depth normals)."""
    return model.descriptors(f.rgb[0], f.depth[0], f.K, mask0)


def start_points(f: DemoFrames, obj: str, mask0: np.ndarray, model: DonModel | None, ref: CanonicalRef | None,
                 s: TrackingSettings, up: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, CanonicalRef | None, np.ndarray | None]:
    """(P, 2) pixels in frame 0, canonical (P, 3), a new CanonicalRef when this demo defines it (``up``: the
    table normal in frame 0, kept with the reference), and (P, 3) frame-0 positions of points registered but
    hidden in this view (NaN elsewhere; None when nothing was registered)."""
    where = f"demo {f.task}/{f.demo} object {obj}"
    cat = f.categories.get(obj, obj)
    if mask0.sum() < s.don.min_mask_pixels:
        raise TrackingError(f"{where}: mask in frame 0 has {int(mask0.sum())} pixels (< {s.don.min_mask_pixels})")
    if model is not None and model.point_descriptors is not None:
        uv, _ = match_in_mask(frame_descriptors(model, f, mask0), mask0, model.point_descriptors,
                              s.don.max_match_distance)
        return uv, model.canonical.astype(np.float32), None, None
    own = ref is not None and ref.source == f"{f.task}/{f.demo}"
    if own:        # this demo fixed the reference and is tracked again (re-sent): the same points as that first time
        ref, fixed = None, ref
    if ref is not None:
        if (ref.descriptors is None or model is None) and s.don.geometric_fallback:
            uv, hidden = geometric_match(f, mask0, ref, s, up)
            return uv, ref.canonical.astype(np.float32), None, hidden
        if ref.descriptors is None or model is None:
            raise TrackingError(f"{where}: correspondences to the first demo {ref.source} need a DON model of "
                                f"category {cat!r} (train one: bikvil don train {cat} --data DIR)")
        if ref.descriptors.shape[1] != model.dim:
            raise TrackingError(f"{where}: the first demo's descriptors have dim {ref.descriptors.shape[1]}, "
                                f"the DON model of {cat!r} has dim {model.dim} (model changed since)")
        uv, _ = match_in_mask(frame_descriptors(model, f, mask0), mask0, ref.descriptors, s.don.max_match_distance)
        return uv, ref.canonical.astype(np.float32), None, None
    uv = sample_candidates(mask0, f.depth[0], f.K, s.don.n_points, s.don.seed, s.lift.min_depth_m)
    z = window_depth(f.depth[0], uv, s.lift.depth_window, s.lift.min_depth_m, mask0)
    can = backproject(uv.astype(np.float64), z.astype(np.float64), f.K).astype(np.float32)
    if own:
        return uv, fixed.canonical.astype(np.float32), None, None
    desc = descriptors_at(frame_descriptors(model, f, mask0), uv) if model is not None else None
    return uv, can, CanonicalRef(obj, cat, can, desc, f"{f.task}/{f.demo}", up), None


def track_demo(f: DemoFrames, s: TrackingSettings, models: dict[str, DonModel] | None = None,
               refs: dict[str, CanonicalRef] | None = None, progress: Progress | None = None,
               backend: FlowBackend | None = None, source: str = "", hands: dict[str, np.ndarray] | None = None,
               on_refs: Callable[[dict[str, CanonicalRef]], None] | None = None) -> DemoResult:
    """Track every object of a demo. ``models``: category → DON model; ``refs``: object → canonical reference
    from the task's first demo; ``hands``: handpose keypoints of the demo's frames (name → (T, 21, 3) camera
    frame, m, NaN where not found; optional, see :mod:`.held`); ``on_refs``, when given, gets the references
    this demo fixes (empty when it fixes none) as soon as frame 0 is segmented, so that the task's other demos
    need not wait for the whole of this one. Raises FrameError / MaskError / TrackingError with a clear
    message."""
    check_frames(f)
    models, refs = models or {}, refs or {}
    prog = progress or (lambda stage, done, total: None)
    prog("masks", 0, 1)
    flows = PairFlows(f.rgb, backend or make_backend(s.flow))
    clock, tm = time.perf_counter, {"points": 0.0}
    start, canon, hidden, new_refs = {}, {}, {}, {}

    def frame0(ids0: np.ndarray) -> None:              # the candidate points: frame 0's masks are final
        t = clock()
        up = frame0_up(f, ids0, s)
        for i, o in enumerate(f.objects):
            cat = f.categories.get(o, o)
            uv, can, ref, hidden[o] = start_points(f, o, ids0 == i + 1, models.get(cat), refs.get(o), s, up)
            start[o], canon[o] = uv, can
            if ref is not None:
                new_refs[o] = ref
        tm["points"] = clock() - t
        if on_refs is not None:
            on_refs(dict(new_refs))

    t0 = clock()
    decided: dict[str, list[bool]] = {}
    ids, poses = object_masks(f, s, flows, progress=lambda t, n: prog("masks", t, n), hands=hands, decided=decided,
                              on_frame0=frame0)
    masks = {o: ids == i + 1 for i, o in enumerate(f.objects)}
    prog("masks", 1, 1)
    t2 = clock()
    tm["masks"] = t2 - t0 - flows.seconds - tm["points"]
    flow0 = flows.seconds
    uv, valid = track_points(f.rgb, start, masks, s.flow, backend,
                             progress=lambda t, n: prog("flow", t, n), flows=flows)
    t3 = clock()
    tm["track"], tm["flow"] = t3 - t2 - (flows.seconds - flow0), flows.seconds
    points, valid3 = {}, {}
    for k, o in enumerate(f.objects):
        points[o], valid3[o] = lift_tracks(uv[o], valid[o], f.depth, f.K, s.lift, masks[o], f.fps, hidden[o],
                                           poses[o] if poses else None, s.masks.prop_depth_tol_m,
                                           decided.get(o) if s.lift.fuse_prior else None)
        prog("lift", k + 1, len(f.objects))
    tm["lift"] = clock() - t3
    tracks = ObjectTracks(
        task=f.task, demo=f.demo, time=NDArray.from_numpy(np.arange(f.T, dtype=np.float64) / max(f.fps, 1e-9)),
        points={o: NDArray.from_numpy(points[o]) for o in f.objects},
        valid={o: NDArray.from_numpy(valid3[o]) for o in f.objects},
        canonical={o: NDArray.from_numpy(canon[o]) for o in f.objects},
        categories={o: f.categories.get(o, o) for o in f.objects}, header=Header(source=source))
    return DemoResult(tracks=tracks, uv=uv, masks=ids, new_refs=new_refs, timings=tm)
