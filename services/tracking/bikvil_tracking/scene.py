"""Scene perception (pure core): one RGB-D snapshot of a new scene → each object of the task model, its pose and
the model's keypoints on it, as a :class:`bikvil_proto.controller.Scene` in the robot base frame.

Inputs: rgb (H, W, 3), depth (H, W) metres (NaN or 0 = unknown), intrinsics K, ``base_from_camera`` (4×4, the
camera's pose in the robot base frame, from the robot's kinematics), the model's objects (name, category) and
each object's canonical reference (:class:`.pipeline.CanonicalRef`: the candidate points the task's first demo
fixed, in that demo's camera frame, with its table normal).

1. **Segment**: table plane (RANSAC) and 3-D clusters above it (:class:`.masks.DepthSegmenter`) at two
   heights: ``min_height_m`` (low enough for a 3 mm table mat) and ``stack_height_m``, so that an object lying
   on a mat is split from it (:func:`segment_snapshot`); clusters touching the border are arms, not objects.
2. **Register** every reference onto every cluster with tracking's registration (:func:`.register.register`:
   turned on the table when the object has a footprint axis, then trimmed ICP), the reference first scaled to
   the instance seen (:func:`_scale`: footprint widths along the table, heights along its normal; clipped to
   1 ± ``scale_range``). It gives x_snapshot ≈ M x_ref + t, M = R S (camera frames).
   **Free space** (:func:`free_space_refine`): shifts along the table and small turns so that the registered
   points do not lie where the camera sees through them (occluders in front are neutral).
3. **Fit cost** of a pair: c = d̄ / ``fit_tol_m`` + Σₖ |ln((fₖ + ε) / (fₖʳᵉᶠ + ε))| / ``size_tol``, where d̄ is
   the trimmed mean distance of the cluster's points to the registered reference (a seen surface lies on the
   object) and f = (largest, smallest footprint width on the table, height extent), ε = 1 cm.
4. **Assignment** (the rule for two objects of one category): the injective object → cluster map minimising
   Σ c + ``layout_weight`` · Σ_pairs |‖cᵢ − cⱼ‖ − ‖cᵢʳᵉᶠ − cⱼʳᵉᶠ‖| / ``layout_scale_m`` — the shapes fit and the
   objects keep the first demo's layout (centroid distances) as closely as possible; clusters left over are
   distractors. An object whose best pair costs more than ``max_cost`` is missing: :class:`SceneError` names it.
5. **Keypoints**: the reference points moved by (M, t); each one within ``DonSettings.fallback_max_m`` of the
   seen surface snaps to it, the others (hidden) keep the registered place.

Output frames: the object frame has its origin at the reference points' centroid and the axes of the first
demo's table frame (z = table normal) turned by the rotation of M (polar factor), so the keypoints in the object frame are the same for every scene;
poses are object → robot base. The Scene's ``base_from_world`` is the identity (its world is the base frame).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from bikvil_proto.common import NDArray
from bikvil_proto.controller import Scene, SceneObject

from bikvil_shared import settings
from bikvil_shared.geometry import align_rotation

from .lift import masked_cloud
from .masks import DepthSegmenter, MaskError, depth_points, split_flat
from .pipeline import CanonicalRef
from .register import footprint_features, footprint_ratio, register, table_frame
from .settings import TrackingSettings

IDENTITY = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


class SceneError(ValueError):
    """The snapshot cannot give the scene; the message names the object or input that is wrong."""


@dataclass
class SceneSettings:
    """Scene perception thresholds (tuned on the synthetic head-camera snapshots, bench/bench_scene.py).
    Override with ``BIKVIL_SCENE_<FIELD>`` (:meth:`from_env`)."""

    min_height_m: float = 0.002      #: object pixels lie this far above the table (a table mat is 3 mm thick)
    stack_height_m: float = 0.005    #: objects standing up rise above this (m): they are split off a flat one
                                     #: they lie on
    plane_inlier_m: float = 0.0015   #: table plane RANSAC inlier distance (m); below the mat's thickness
    min_cluster_pixels: int = 150    #: smaller clusters above the table are noise (pixels)
    max_points: int = 3000           #: points of a cluster used to register and score (subsampled)
    fit_tol_m: float = 0.005         #: distance scale of the fit cost (m)
    size_tol: float = 0.25           #: log-ratio scale of the size term of the fit cost (≈ 28 % larger)
    max_cost: float = 8.0            #: a pair costing more is no match: the object is missing
    layout_weight: float = 0.3       #: weight of the first demo's layout in the assignment
    layout_scale_m: float = 0.1      #: distance scale of the layout term (m)
    scale_range: float = 0.2         #: instances differ in size: the reference is scaled by the ratio of the
                                     #: footprint widths, clipped to 1 ± this (0 = never scaled)
    refine_shift_m: float = 0.04     #: free-space refinement: shifts up to this along the table (m); 0 = off
    refine_size_frac: float = 0.25   #: ... or up to this fraction of the object's largest width (large trays)
    refine_step_m: float = 0.005     #: ... the final grid step (m; a coarse grid of reach / 8 comes first)
    refine_yaw_deg: float = 10.0     #: ... and turns up to this about the table normal (deg)
    refine_yaw_step_deg: float = 5.0 #: ... in steps of this (deg)
    free_tol_m: float = 0.01         #: a point violates free space when the camera sees this far behind it (m)
    table_tol_m: float = 0.001       #: ... or this far behind it where the pixel is bare table (m)
    refine_flip: bool = False        #: ... also tries the object turned by 180° (an axis registered the wrong way)
    upright: bool = True             #: objects of a new scene stand on the table as they stood in the first
                                     #: demo's frame 0: the registration is turned so that the reference's table
                                     #: normal is the snapshot's (no tilt; a round object's free ICP tilts a
                                     #: partial view, 38° on the real Azure Kinect mug); False = free rotation

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> "SceneSettings":
        """Defaults overridden by ``BIKVIL_SCENE_<FIELD>`` or a settings file ``BIKVIL_SCENE_SETTINGS`` (the shared
        loader, :func:`bikvil_shared.settings.load`); a bad value raises a SettingsError naming the variable."""
        return settings.load(cls, "scene", env)


@dataclass
class Found:
    """One object found: its cluster, fit cost, (R, t) from the reference camera to the snapshot camera,
    keypoints in the snapshot camera (P, 3) and the object → base pose with the keypoints in the object frame."""

    name: str
    category: str
    cluster: int
    cost: float
    R: np.ndarray          #: rotation × the instance's scale estimate (3×3, x_snapshot = R x_ref + t)
    t: np.ndarray
    keypoints_cam: np.ndarray
    pose_base: np.ndarray
    points_obj: np.ndarray


@dataclass
class ScenePerception:
    found: dict[str, Found]
    costs: dict[str, list[float]]          #: object → fit cost of every cluster (inf: not registered)
    n_clusters: int
    masks: list[np.ndarray] = field(default_factory=list)

    def scene(self) -> Scene:
        return to_scene(self)


def segment_snapshot(depth: np.ndarray, K: np.ndarray, s: TrackingSettings, ss: SceneSettings
                     ) -> tuple[list[np.ndarray], tuple[np.ndarray, float]]:
    """(cluster masks, table plane (n, d): n·x + d = 0, n (3,) in the camera frame towards the camera).

    Two height levels: clusters above ``min_height_m`` (flat objects such as a mat, with whatever lies on
    them) and above ``stack_height_m`` (objects standing up). A low cluster that the high clusters inside it
    cover less than half of is a flat object; it is kept without them (a banana lying on a mat: the mat and the
    banana); the high clusters are kept as they are."""
    def level(h: float, plane=None):
        ms = type(s.masks)(**{**s.masks.__dict__, "min_height_m": h, "plane_inlier_m": ss.plane_inlier_m,
                              "min_cluster_pixels": ss.min_cluster_pixels, "sam_checkpoint": ""})
        seg = DepthSegmenter(K, [], ms)
        seg.plane = plane
        return seg._clusters(depth)[1], seg.plane

    try:
        low, plane = level(ss.min_height_m)
        high, _ = level(ss.stack_height_m, plane)
    except MaskError as e:
        raise SceneError(f"snapshot: no table plane found in the depth ({e})") from None
    return list(high) + split_flat(low, high, ss.min_cluster_pixels), plane


def _register(src: np.ndarray, ref: CanonicalRef, cloud: np.ndarray, up: np.ndarray, scale: np.ndarray,
              s: TrackingSettings, upright: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(M, t) with x_snapshot ≈ M x_ref + t, M = R·S, S = ``scale`` (3×3, about the reference centroid):
    tracking's registration of the scaled reference onto the cluster's cloud. ``upright``: M is then turned by
    the smallest rotation Q taking R·n_ref to n_snap (both table normals), about the moved centroid:
    M' = Q M, t' = t + (M − M') c."""
    c = src.mean(axis=0)
    R0, t0 = register(c + (src - c) @ scale.T, ref.up, cloud, up, s.lift, s.don)
    M, t = R0 @ scale, t0 + R0 @ (c - scale @ c)
    if not upright or ref.up is None:
        return M, t
    Q = align_rotation(R0 @ np.asarray(ref.up, float), np.asarray(up, float))
    return Q @ M, t + (M - Q @ M) @ c


def _scale(src: np.ndarray, ref: CanonicalRef, cloud: np.ndarray, plane: tuple[np.ndarray, float],
           f_view: np.ndarray, f_ref: np.ndarray, ss: "SceneSettings") -> np.ndarray:
    """S (3×3): the reference scaled to the instance seen — along the table by the geometric mean ratio of the
    footprint widths, along the table normal by the ratio of the heights (the seen top above the snapshot's
    table, against the reference's extent along its normal); each clipped to 1 ± ``scale_range``."""
    lo, hi = 1 - ss.scale_range, 1 + ss.scale_range
    sxy = footprint_ratio(f_view, f_ref, ss.scale_range)
    if ref.up is None:
        return np.eye(3) * sxy
    n, d = plane
    top = float(np.percentile(cloud @ n + d, 98))
    h = src @ (np.asarray(ref.up, float) / np.linalg.norm(ref.up))
    ext = float(np.percentile(h, 98) - np.percentile(h, 2))
    sz = float(np.clip((top + 0.005) / (ext + 0.005), lo, hi))
    A = table_frame(ref.up)
    return A.T @ np.diag([sxy, sxy, sz]) @ A


def free_space_refine(src: np.ndarray, R: np.ndarray, t: np.ndarray, depth: np.ndarray, K: np.ndarray,
                      up: np.ndarray, ss: "SceneSettings", table: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Shift and turn the registration on the table so that the reference points stay where the camera does not
    see through them: a point x (camera frame) projected to pixel p violates free space when the depth seen there
    is farther than x_z + ``free_tol_m`` (the camera sees the table behind where the object should be), or
    farther at all (by ``table_tol_m``) where the pixel is bare ``table`` (H, W bool: a flat mat is only 3 mm
    high); points behind nearer surfaces (the object's far side, a hand) are neutral. Searched, coarse then fine: shifts
    along the table within ± max(``refine_shift_m``, ``refine_size_frac`` × the object's largest width) on a
    grid of reach / 8, then within one coarse step on a grid of ``refine_step_m``; turns of ± ``refine_yaw_deg``
    about the table normal through the points' centroid (and those turned by 180° with ``refine_flip``: a footprint
    axis registered the wrong way round); the fewest violations win, the smallest change among ties."""
    if ss.refine_shift_m <= 0:
        return R, t
    from bikvil_shared.geometry import rotation_about

    H, W = depth.shape
    F = table_frame(up)

    def search(R, t, reach: float, step: float, yaws: np.ndarray):
        moved = src @ R.T + t
        c = moved.mean(axis=0)
        steps = np.arange(-reach, reach + 1e-9, step)
        gx, gy = np.meshgrid(steps, steps)
        shifts = gx.ravel()[:, None] * F[0] + gy.ravel()[:, None] * F[1]                  # (S, 3)
        best = None
        for yaw in yaws:
            Rz = rotation_about(up, yaw)
            X = ((moved - c) @ Rz.T + c)[None] + shifts[:, None]                          # (S, P, 3)
            z = np.maximum(X[..., 2], 1e-6)
            u = np.clip(np.round(K[0, 0] * X[..., 0] / z + K[0, 2]).astype(int), -1, W)
            v = np.clip(np.round(K[1, 1] * X[..., 1] / z + K[1, 2]).astype(int), -1, H)
            inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
            uc, vc = np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)
            seen = depth[vc, uc]
            through = seen > z + ss.free_tol_m
            if table is not None:
                through |= table[vc, uc] & (seen > z + ss.table_tol_m)
            viol = np.round((inside & (seen > 0) & through).mean(axis=1), 3)                # (S,)
            change = np.linalg.norm(shifts, axis=1) + abs(yaw) * 0.1
            k = np.lexsort((change, viol))[0]
            if best is None or (viol[k], change[k]) < best[0]:
                best = ((viol[k], change[k]), Rz, shifts[k])
        _, Rz, d = best
        return Rz @ R, Rz @ (t - c) + c + d

    q = (src @ R.T + t) @ F[:2].T
    reach = max(ss.refine_shift_m, ss.refine_size_frac * float(np.ptp(q, axis=0).max()))
    coarse = max(ss.refine_step_m, reach / 8)
    yaw_step = max(ss.refine_yaw_step_deg, 1e-3)
    yaws = np.deg2rad(np.arange(-ss.refine_yaw_deg, ss.refine_yaw_deg + 1e-9, yaw_step))
    if ss.refine_flip:
        yaws = np.r_[yaws, yaws + np.pi]
    R, t = search(R, t, reach, coarse, yaws)
    return search(R, t, coarse, ss.refine_step_m, np.deg2rad([-yaw_step / 2, 0.0, yaw_step / 2]))


def _fit_cost(ref_pts: np.ndarray, ref_feat: np.ndarray, moved: np.ndarray, cloud: np.ndarray,
              s: TrackingSettings, ss: SceneSettings, cloud_feat: np.ndarray) -> float:
    d, _ = cKDTree(moved).query(cloud)
    keep = max(3, int(s.lift.icp_trim * len(d)))
    on = float(np.sort(d)[:keep].mean()) / ss.fit_tol_m
    size = float(np.abs(np.log((cloud_feat + 0.01) / (ref_feat + 0.01))).sum()) / ss.size_tol
    return on + size


def perceive(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, base_from_camera: np.ndarray,
             objects: list[tuple[str, str]], refs: dict[str, CanonicalRef], s: TrackingSettings | None = None,
             ss: SceneSettings | None = None, carry: dict[str, np.ndarray] | None = None) -> ScenePerception:
    """Find every (name, category) of ``objects`` in the snapshot (see the module). ``carry``: object → (P, 3)
    points in the reference camera to move onto the scene instead of the reference points (no snapping).
    Raises SceneError naming what is missing or wrong."""
    s, ss = s or TrackingSettings(), ss or SceneSettings()
    if depth is None or depth.ndim != 2 or not np.any(np.nan_to_num(depth) > s.lift.min_depth_m):
        raise SceneError("snapshot: no depth (scene perception needs registered depth with the colour image)")
    if not objects:
        raise SceneError("the task model has no objects to find")
    B = np.asarray(base_from_camera, float)
    if B.shape != (4, 4) or not np.isfinite(B).all():
        raise SceneError("snapshot: base_from_camera must be a finite 4×4 transform")
    for name, cat in objects:
        if name not in refs:
            raise SceneError(f"object {name!r} (category {cat!r}): the task has no canonical reference for it "
                             "(no demo of the task has been tracked yet)")
    d = np.nan_to_num(depth.astype(np.float32), nan=0.0)
    clusters, plane = segment_snapshot(d, K, s, ss)
    up = plane[0]
    if not clusters:
        raise SceneError(f"object {objects[0][0]!r} (category {objects[0][1]!r}) not found: nothing stands on the "
                         "table in the snapshot")
    snap_frame = table_frame(up)
    table_px = (d > 0) & (np.abs(depth_points(d, K) @ plane[0] + plane[1]) < ss.min_height_m)
    clouds = [masked_cloud(d, c, K, s.lift, ss.max_points) for c in clusters]
    feats = [None if c is None else footprint_features(c, snap_frame) for c in clouds]
    names = [n for n, _ in objects]
    costs = {n: [np.inf] * len(clusters) for n in names}
    reg: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}
    for n, _ in objects:
        ref = refs[n]
        src = ref.canonical.astype(np.float64)
        src = src[np.isfinite(src).all(axis=1)]
        rf = footprint_features(src, table_frame(ref.up) if ref.up is not None else np.eye(3))
        for k, cloud in enumerate(clouds):
            if cloud is None:
                continue
            size = float(np.abs(np.log((feats[k] + 0.01) / (rf + 0.01))).sum()) / ss.size_tol
            if size > ss.max_cost:     # far too big or too small: not worth registering
                continue
            scale = _scale(src, ref, clouds[k], plane, feats[k], rf, ss)
            R, t = _register(src, ref, cloud, up, scale, s, ss.upright)
            R, t = free_space_refine(src, R, t, d, K, up, ss, table_px)
            reg[(n, k)] = (R, t)
            costs[n][k] = _fit_cost(src, rf, src @ R.T + t, cloud, s, ss, feats[k])
    best = _assign(names, refs, clusters, costs, reg, ss)
    missing = [n for n in names if best.get(n) is None]
    if missing:
        n = missing[0]
        c = min(costs[n]) if costs[n] else np.inf
        why = (f"none fits it (best fit cost {c:.1f} > max_cost {ss.max_cost})" if c > ss.max_cost else
               "the ones that fit it fit the other objects better")
        raise SceneError(f"object {n!r} (category {dict(objects)[n]!r}) not found in the snapshot: "
                         f"{len(clusters)} objects stand on the table, {why}")
    full = {}
    found = {}
    for n, cat in objects:
        k = best[n]
        R, t = reg[(n, k)]
        ref = refs[n]
        pts = (carry or {}).get(n)
        if pts is None:
            src = ref.canonical.astype(np.float64)
            moved = src @ R.T + t
            if k not in full:
                full[k] = masked_cloud(d, clusters[k], K, s.lift, max_points=200000)
            dist, j = cKDTree(full[k]).query(moved)
            snap = (dist <= s.don.fallback_max_m)[:, None]
            kp = np.where(snap, full[k][j], moved)
        else:
            src = ref.canonical.astype(np.float64)
            kp = np.asarray(pts, float) @ R.T + t
        # object frame: origin at the reference centroid, axes of the first demo's table frame
        A = table_frame(ref.up) if ref.up is not None else np.eye(3)
        c_ref = np.nanmean(src, axis=0)
        T_oc = np.eye(4)
        U, _, Vt = np.linalg.svd(R)                       # the rotation of M = R S (polar decomposition)
        T_oc[:3, :3], T_oc[:3, 3] = U @ Vt @ A.T, R @ c_ref + t
        pose = B @ T_oc
        pts_obj = (kp - T_oc[:3, 3]) @ T_oc[:3, :3]
        found[n] = Found(n, cat, k, float(costs[n][k]), R, t, kp, pose, pts_obj)
    return ScenePerception(found, costs, len(clusters), clusters)


def _assign(names: list[str], refs: dict[str, CanonicalRef], clusters: list, costs: dict[str, list[float]],
            reg: dict, ss: SceneSettings) -> dict[str, int | None]:
    """The object → cluster map of the module's step 4 (None: missing)."""
    cand = {n: [k for k, c in enumerate(costs[n]) if c <= ss.max_cost] for n in names}
    ref_c = {n: np.nanmean(refs[n].canonical.astype(np.float64), axis=0) for n in names}
    best, best_total = {n: None for n in names}, np.inf
    options = [cand[n] + [None] for n in names]
    for combo in itertools.product(*options):
        used = [k for k in combo if k is not None]
        if len(used) != len(set(used)):
            continue
        total = sum(costs[n][k] if k is not None else 10 * ss.max_cost for n, k in zip(names, combo))
        if total >= best_total:
            continue
        cen = {n: ref_c[n] @ reg[(n, k)][0].T + reg[(n, k)][1] for n, k in zip(names, combo) if k is not None}
        for a, b in itertools.combinations(cen, 2):
            total += ss.layout_weight * abs(np.linalg.norm(cen[a] - cen[b]) -
                                            np.linalg.norm(ref_c[a] - ref_c[b])) / ss.layout_scale_m
        if total < best_total:
            best, best_total = dict(zip(names, combo)), total
    return best


def answer(req, refs: dict[str, CanonicalRef], s: TrackingSettings | None = None,
           ss: SceneSettings | None = None) -> Scene:
    """A :class:`bikvil_proto.perception.SceneRequest` → its Scene: the snapshot decoded and checked, every
    object of the task (those whose canonical reference a demo fixed) perceived. SceneError / FrameError say why
    not."""
    from .frames import FrameError, decode_batch

    if not refs:
        raise SceneError(f"task {req.task!r}: no canonical references (no demo of the task has been tracked yet)")
    if len(req.frame.rgb) != 1:
        raise SceneError(f"snapshot: {len(req.frame.rgb)} frames; a snapshot is one frame")
    if len(req.frame.depth) != 1:
        raise SceneError("snapshot: no depth (scene perception needs registered depth with the colour image)")
    try:
        rgb, depth, _ = decode_batch(req.frame)
    except FrameError as e:
        raise SceneError(f"snapshot: {e}") from None
    B = np.asarray(req.base_from_camera, float).reshape(4, 4)
    objects = sorted((n, r.category) for n, r in refs.items())
    p = perceive(rgb[0], depth[0], _K(req.frame.camera), B, objects, refs, s, ss)
    return p.scene()


def _K(c) -> np.ndarray:
    return np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])


def to_scene(p: ScenePerception) -> Scene:
    """The controller's Scene: every found object with its pose (object → base) and keypoints (object frame)."""
    return Scene(objects=[SceneObject(name=f.name, category=f.category, pose=[float(x) for x in f.pose_base.ravel()],
                                      points=NDArray.from_numpy(f.points_obj.astype(np.float64)))
                          for f in p.found.values()], base_from_world=list(IDENTITY))
