"""Multi-view renders of object instances with dense cross-instance correspondence (descriptor training data).

``render_views(category, n_instances, n_views, out_dir, seed)`` writes ``out_dir/<category>/<instance>/<view>.npz``
with ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres (NaN where no surface), ``mask`` (H, W) bool (the
object), ``K`` (3, 3), ``cam_to_obj`` (4, 4), ``xyz_canon`` (H, W, 3) float32 — the seen surface point mapped onto
the category's canonical instance (NaN off the object) — and ``points_px`` (P, 2) float32 pixel positions of the
P candidate points (NaN where outside the image or hidden). ``out_dir/<category>/canonical.npz`` holds the
canonical instance's ``points`` (P, 3), ``vertices`` and ``faces``.

Dense mapping: instances of a category are built from the same parametric patches, so vertex k of every
instance is the same (patch, u, v) as vertex k of the canonical instance and barycentric interpolation of the
canonical vertices maps any hit point. When an instance's mesh topology differs from the canonical one, the
point is mapped by its K nearest candidate points: x_canon = Σ w_j (canonical_j + (x - points_j)), w ∝ 1/d.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bikvil_shared.camera import look_at

from .render import FrameMeshes, Geom, Raycaster, RenderSettings, interpolate, shade_flow, table_geom, transform


@dataclass(frozen=True)
class ViewSettings:
    """Camera sampling and output size of the multi-view renders."""

    width: int = 320                        #: image width, pixels
    height: int = 240                       #: image height, pixels
    fov_deg: float = 55.0                   #: horizontal field of view
    elevation_deg: tuple[float, float] = (15.0, 75.0)   #: camera elevation above the table, range
    fill: tuple[float, float] = (0.7, 1.1)  #: object radius / half image height, range (how much it fills)
    roll_deg: float = 15.0                  #: camera roll up to ± this
    target_jitter: float = 0.15             #: look-at point jitter, fraction of the object radius
    visible_tol_m: float = 0.004            #: a candidate point is visible if the depth there is within this
    knn: int = 4                            #: neighbours for the fallback dense mapping


def dense_canonical_map(inst, canon, knn: int = 4):
    """Per-vertex canonical positions (V, 3) for ``inst`` (see the module docstring)."""
    if len(inst.vertices) == len(canon.vertices) and np.array_equal(inst.faces, canon.faces):
        return np.asarray(canon.vertices, float)
    from scipy.spatial import cKDTree
    d, j = cKDTree(inst.points).query(inst.vertices, k=knn)
    w = 1.0 / np.maximum(d, 1e-6)
    w /= w.sum(1, keepdims=True)
    est = canon.canonical[j] + (inst.vertices[:, None, :] - inst.points[j])
    return np.sum(w[..., None] * est, axis=1)


def sample_camera(inst, rng: np.random.Generator, vs: ViewSettings) -> tuple[np.ndarray, np.ndarray]:
    """(K, world_to_cam) of a random view of ``inst`` resting at the world origin."""
    f = 0.5 * vs.width / np.tan(np.radians(vs.fov_deg) / 2)
    K = np.array([[f, 0, (vs.width - 1) / 2], [0, f, (vs.height - 1) / 2], [0, 0, 1]])
    lo, hi = inst.vertices.min(0), inst.vertices.max(0)
    centre, radius = (lo + hi) / 2, max(np.linalg.norm(hi - lo) / 2, 0.02)
    half_fov_v = np.arctan(0.5 * vs.height / f)
    dist = radius / (rng.uniform(*vs.fill) * np.tan(half_fov_v))
    az = rng.uniform(0, 2 * np.pi)
    el = np.radians(rng.uniform(*vs.elevation_deg))
    target = centre + rng.uniform(-1, 1, 3) * vs.target_jitter * radius
    eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return K, look_at(eye, target, np.radians(rng.uniform(-vs.roll_deg, vs.roll_deg)))


def render_view(inst, canon_vertices: np.ndarray, K: np.ndarray, world_to_cam: np.ndarray,
                vs: ViewSettings, rs: RenderSettings, light_world: np.ndarray) -> dict[str, np.ndarray]:
    """One view of ``inst`` (object frame = world frame) on a table; the arrays of a view file."""
    obj = Geom(inst.name, transform(world_to_cam, inst.vertices), np.asarray(inst.faces), np.asarray(inst.colors),
               np.asarray(inst.vertices), mask_id=1, texture_amplitude=rs.texture_amplitude, seed=101)
    meshes = FrameMeshes([table_geom(world_to_cam, rs), obj])
    hits = Raycaster(K, vs.width, vs.height).cast(meshes)
    light = world_to_cam[:3, :3] @ light_world
    rgb, _ = shade_flow(hits, meshes, None, K, light / np.linalg.norm(light), rs)
    mask = hits.geom == 1
    H, W = mask.shape
    canon_all = np.full((len(meshes.V), 3), np.nan, np.float32)
    canon_all[meshes.v_off[1]:meshes.v_off[2]] = canon_vertices
    idx, xyz = interpolate(hits, meshes.F, canon_all)
    xyz_canon = np.full((H * W, 3), np.nan, np.float32)
    xyz_canon[idx] = xyz
    # candidate points: project, keep those whose pixel shows this object at the point's depth
    pc = transform(world_to_cam, inst.points)
    uv = np.stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]], -1)
    ui, vi = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    inside = (pc[:, 2] > 0) & (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    vis = np.zeros(len(pc), bool)
    u_in, v_in = ui[inside], vi[inside]
    vis[inside] = mask[v_in, u_in] & (np.abs(hits.depth[v_in, u_in] - pc[inside, 2]) < vs.visible_tol_m)
    points_px = np.where(vis[:, None], uv, np.nan).astype(np.float32)
    return {"rgb": rgb, "depth": hits.depth.astype(np.float32), "mask": mask, "K": K.astype(np.float64),
            "cam_to_obj": np.linalg.inv(world_to_cam), "xyz_canon": xyz_canon.reshape(H, W, 3),
            "points_px": points_px}


def render_views(category: str, n_instances: int, n_views: int, out_dir, seed: int = 0,
                 settings: ViewSettings = ViewSettings(), render: RenderSettings = RenderSettings(),
                 progress=None) -> list[Path]:
    """Render ``n_views`` random views of each of ``n_instances`` random instances of ``category``.

    Files: ``out_dir/<category>/<instance:03d>/<view:03d>.npz`` (keys in the module docstring) and
    ``out_dir/<category>/canonical.npz``. Deterministic for a seed. ``progress(done, total)`` after each view.
    """
    from bikvil_shared.objects import canonical_instance, make_instance
    rng = np.random.default_rng(seed)
    canon = canonical_instance(category)
    root = Path(out_dir) / category
    root.mkdir(parents=True, exist_ok=True)
    np.savez(root / "canonical.npz", points=canon.canonical.astype(np.float32),
             vertices=canon.vertices.astype(np.float32), faces=canon.faces.astype(np.int32))
    paths, done = [], 0
    for i in range(n_instances):
        inst = make_instance(category, rng, name=f"{category}_{i:03d}")
        canon_v = dense_canonical_map(inst, canon, settings.knn)
        (root / f"{i:03d}").mkdir(exist_ok=True)
        for v in range(n_views):
            K, wc = sample_camera(inst, rng, settings)
            light = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), 1.0])
            table_rs = RenderSettings(**{**render.__dict__,
                                         "table_color": tuple(rng.uniform(0.25, 0.85, 3))})
            arrays = render_view(inst, canon_v, K, wc, settings, table_rs, light)
            p = root / f"{i:03d}" / f"{v:03d}.npz"
            np.savez_compressed(p, **arrays)
            paths.append(p)
            done += 1
            if progress:
                progress(done, n_instances * n_views)
    return paths
