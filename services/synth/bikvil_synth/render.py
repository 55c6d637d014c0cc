"""CPU ray-cast renderer (open3d ``RaycastingScene``): RGB, depth, object-id masks and ground-truth optical flow.

One ray per pixel centre, direction d = K⁻¹ (u, v, 1)ᵀ in the camera frame (OpenCV axes), so the hit distance
t along d *is* the depth z. For a hit on triangle (v0, v1, v2) with barycentrics (a, b) the surface point is
p = (1-a-b) v0 + a v1 + b v2, which gives

- colour: the same interpolation of vertex colours, times a procedural texture (3-D value noise of the point's
  position in the mesh's own frame, so it moves with the object) and Lambert shading
  c = albedo · (ambient + diffuse · max(0, n·l)) with a fixed light direction l and n the barycentric
  interpolation of area-weighted vertex normals (smooth shading);
- optical flow: the same barycentric point on the next frame's mesh, projected with K, minus (u, v).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:
    import open3d as o3d
except ImportError as e:  # pragma: no cover - environment problem, explained
    raise ImportError(f"bikvil_synth.render needs open3d (and Debian's libusb-1.0-0): {e}") from None

from .scene import Camera, SynthDemo


@dataclass(frozen=True)
class RenderSettings:
    """Look of the rendered images."""

    ambient: float = 0.35                     #: light reaching surfaces facing away from the lamp
    diffuse: float = 0.65                     #: Lambert term weight
    light_dir: tuple[float, float, float] = (0.35, -0.45, 1.0)   #: direction towards the lamp, world frame
    texture_cell_m: float = 0.008             #: size of the finest texture blobs on objects, metres
    texture_amplitude: float = 0.22           #: relative albedo variation of object texture (optical-flow features)
    hand_texture_amplitude: float = 0.05      #: hands stay smooth skin so hand detectors see hands
    table_size_m: float = 3.0                 #: side of the square table plane at z = 0
    table_color: tuple[float, float, float] = (0.58, 0.60, 0.63)   #: grey: contrasts with skin
    table_texture_amplitude: float = 0.25
    background: tuple[float, float, float] = (0.78, 0.80, 0.84)  #: colour where no ray hits (depth unknown)


@dataclass
class Geom:
    """A mesh to render, with vertices already in the CAMERA frame.

    ``tex`` (V, 3): where each vertex sits in the mesh's own frame (drives the texture so it sticks to the
    surface); ``mask_id``: value in the object-id mask (0 = not an object); ``hand_id``: 1 left, 2 right, 0 none;
    ``seed`` shifts the texture so two meshes never share a pattern.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    tex: np.ndarray
    mask_id: int = 0
    hand_id: int = 0
    texture_amplitude: float = 0.2
    seed: int = 0


@dataclass
class Hits:
    """Ray-cast result for a rectangle of pixels whose top-left pixel is ``origin`` (u0, v0); ``geom`` -1 where
    nothing was hit. (h, w) is the rectangle's size (the whole image unless a region was cast)."""

    depth: np.ndarray        # (h, w) float32 metres, NaN where nothing was hit
    geom: np.ndarray         # (h, w) int index into the frame's geom list
    face: np.ndarray         # (h, w) int face index (into the frame's concatenated faces)
    bary: np.ndarray         # (h, w, 2) float32 (a, b)
    normal: np.ndarray       # (h, w, 3) float32 camera-frame face normal, facing the camera
    origin: tuple[int, int] = (0, 0)


def scaled_K(camera: Camera, width: int, height: int) -> np.ndarray:
    """The camera's K for an image of ``width``×``height`` (same field of view)."""
    K = np.asarray(camera.K, float).copy()
    K[0] *= width / camera.width
    K[1] *= height / camera.height
    return K


def transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


_LATTICE = np.random.default_rng(20240513).random((64, 64, 64)).astype(np.float32)


def value_noise(p: np.ndarray, cell: float) -> np.ndarray:
    """Smooth 3-D value noise in [0, 1] at points ``p`` (N, 3): trilinear interpolation of a random lattice
    with spacing ``cell`` metres (the lattice repeats every 64 cells)."""
    q = (p / cell).astype(np.float32)
    i0 = np.floor(q)
    f = q - i0
    f = f * f * (3 - 2 * f)
    i0 = i0.astype(np.int64) & 63
    i1 = (i0 + 1) & 63
    out = np.zeros(len(p), np.float32)
    for dx, ix in ((0, i0[:, 0]), (1, i1[:, 0])):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy, iy in ((0, i0[:, 1]), (1, i1[:, 1])):
            wxy = wx * (f[:, 1] if dy else 1 - f[:, 1])
            out += wxy * (1 - f[:, 2]) * _LATTICE[ix, iy, i0[:, 2]] + wxy * f[:, 2] * _LATTICE[ix, iy, i1[:, 2]]
    return out


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit vertex normals (V, 3): the area-weighted sum of the adjacent face normals (smooth shading)."""
    if len(F) == 0:
        return np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    vn = np.stack([sum(np.bincount(F[:, k], weights=fn[:, c], minlength=len(V)) for k in range(3))
                   for c in range(3)], -1)
    return (vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)).astype(np.float32)


class FrameMeshes:
    """All meshes of one frame concatenated, so every per-pixel lookup is a single gather."""

    def __init__(self, geoms: list[Geom]):
        geoms = [g for g in geoms if len(g.faces)]
        self.geoms = geoms
        if not geoms:   # nothing to render: empty arrays with the right shapes
            geoms = [Geom("", np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros((0, 3)), np.zeros((0, 3)))]
        self.names = [g.name for g in geoms]
        nv = [len(g.vertices) for g in geoms]
        self.v_off = np.cumsum([0] + nv)
        self.V = np.concatenate([g.vertices for g in geoms]).astype(np.float32)
        self.F = np.concatenate([g.faces + o for g, o in zip(geoms, self.v_off[:-1])]).astype(np.int64)
        self.face_geom = np.concatenate([np.full(len(g.faces), k) for k, g in enumerate(geoms)])
        self.colors = np.concatenate([g.colors for g in geoms]).astype(np.float32)
        # texture coordinates, shifted per mesh so two meshes never share a pattern
        self.tex = np.concatenate([g.tex + 1.37 * g.seed for g in geoms]).astype(np.float32)
        self.amp = np.array([g.texture_amplitude for g in geoms], np.float32)
        self.normals = vertex_normals(self.V, self.F)
        self.mask_ids = np.array([g.mask_id for g in geoms] + [0], np.uint8)
        self.hand_ids = np.array([g.hand_id for g in geoms] + [0], np.uint8)

    def aligned_vertices(self, nxt: "FrameMeshes") -> np.ndarray:
        """The next frame's vertices in this frame's layout (NaN for meshes that vanished or changed)."""
        out = np.full_like(self.V, np.nan)
        where = {n: k for k, n in enumerate(nxt.names)}
        for k, name in enumerate(self.names):
            j = where.get(name)
            a, b = self.v_off[k], self.v_off[k + 1]
            if j is not None and nxt.v_off[j + 1] - nxt.v_off[j] == b - a:
                out[a:b] = nxt.V[nxt.v_off[j]:nxt.v_off[j + 1]]
        return out


class Raycaster:
    """Casts one ray per pixel through a set of meshes given in the camera frame."""

    def __init__(self, K: np.ndarray, width: int, height: int):
        self.K, self.w, self.h = np.asarray(K, float), int(width), int(height)
        u, v = np.meshgrid(np.arange(self.w, dtype=np.float64), np.arange(self.h, dtype=np.float64))
        d = np.stack([(u - self.K[0, 2]) / self.K[0, 0], (v - self.K[1, 2]) / self.K[1, 1], np.ones_like(u)], -1)
        self.dirs = d.astype(np.float32)

    def region(self, V: np.ndarray, margin: int = 2) -> tuple[int, int, int, int]:
        """Pixel rectangle (u0, u1, v0, v1) that contains the projection of camera-frame points ``V``."""
        if len(V) == 0:
            return 0, 0, 0, 0
        if V[:, 2].min() <= 1e-6:                       # something at or behind the camera: whole image
            return 0, self.w, 0, self.h
        u = self.K[0, 0] * V[:, 0] / V[:, 2] + self.K[0, 2]
        v = self.K[1, 1] * V[:, 1] / V[:, 2] + self.K[1, 2]
        def span(x, n):
            return int(np.clip(np.floor(x.min()) - margin, 0, n)), int(np.clip(np.ceil(x.max()) + margin + 1, 0, n))
        return (*span(u, self.w), *span(v, self.h))

    def cast(self, m: FrameMeshes, region: tuple[int, int, int, int] | None = None) -> Hits:
        """Ray-cast all pixels, or only those inside ``region`` (u0, u1, v0, v1) giving region-sized Hits."""
        u0, u1, v0, v1 = region if region is not None else (0, self.w, 0, self.h)
        dirs = self.dirs[v0:v1, u0:u1]
        h, w = dirs.shape[:2]
        if len(m.F) == 0 or h == 0 or w == 0:
            return Hits(np.full((h, w), np.nan, np.float32), np.full((h, w), -1, np.int64),
                        np.full((h, w), -1, np.int64), np.zeros((h, w, 2), np.float32),
                        np.zeros((h, w, 3), np.float32), (u0, v0))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(m.V), o3d.core.Tensor(m.F.astype(np.uint32)))
        rays = np.concatenate([np.zeros_like(dirs), dirs], -1)
        r = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
        t = r["t_hit"].numpy()
        hit = np.isfinite(t)
        prim = np.where(hit, r["primitive_ids"].numpy().astype(np.int64), -1)
        geom = np.where(hit, m.face_geom[np.maximum(prim, 0)], -1)
        n = r["primitive_normals"].numpy()
        n = np.where((np.sum(n * dirs, -1) > 0)[..., None], -n, n)
        return Hits(np.where(hit, t, np.nan).astype(np.float32), geom, prim, r["primitive_uvs"].numpy(),
                    n.astype(np.float32), (u0, v0))


def interpolate(hits: Hits, F: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flat indices of hit pixels, barycentric interpolation (N, D) of per-vertex attribute ``A`` there)."""
    idx = np.flatnonzero(hits.geom >= 0)
    tri = F[hits.face.ravel()[idx]]
    ab = hits.bary.reshape(-1, 2)[idx]
    a, b = ab[:, 0:1], ab[:, 1:2]
    return idx, (1 - a - b) * A[tri[:, 0]] + a * A[tri[:, 1]] + b * A[tri[:, 2]]


def shade_flow(hits: Hits, m: FrameMeshes, nxt: FrameMeshes | None, K: np.ndarray, light_cam: np.ndarray,
               s: RenderSettings) -> tuple[np.ndarray, np.ndarray | None]:
    """RGB (h, w, 3) uint8 — vertex colour × texture × Lambert shading, background colour where no hit — and
    optical flow (h, w, 2) float32 pixels to the next frame (NaN where no hit or the mesh is gone; None
    without a next frame), both of the size of ``hits``."""
    H, W = hits.depth.shape
    u0, v0 = hits.origin
    attrs = [m.colors, m.tex, m.normals] + ([m.aligned_vertices(nxt)] if nxt is not None else [])
    idx, vals = interpolate(hits, m.F, np.concatenate(attrs, 1))
    img = np.empty((H * W, 3), np.float32)
    img[:] = s.background
    albedo, tex = vals[:, 0:3], vals[:, 3:6]
    noise = 0.6 * value_noise(tex, s.texture_cell_m) + 0.4 * value_noise(tex, s.texture_cell_m * 2.9)
    amp = m.amp[hits.geom.ravel()[idx]]
    albedo *= (1 + amp * (2 * noise - 1))[:, None]
    face_n = hits.normal.reshape(-1, 3)[idx]
    n = vals[:, 6:9] / np.maximum(np.linalg.norm(vals[:, 6:9], axis=1, keepdims=True), 1e-9)
    n *= np.where(np.sum(n * face_n, 1) < 0, -1.0, 1.0)[:, None]    # smooth normal on the camera's side
    lam = np.clip(n @ light_cam.astype(np.float32), 0, None)
    img[idx] = albedo * (s.ambient + s.diffuse * lam)[:, None]
    rgb = (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(H, W, 3)
    if nxt is None:
        return rgb, None
    fl = np.full((H * W, 2), np.nan, np.float32)
    p = vals[:, 9:12]
    with np.errstate(invalid="ignore", divide="ignore"):
        fl[idx, 0] = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2] - (idx % W + u0)
        fl[idx, 1] = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2] - (idx // W + v0)
    return rgb, fl.reshape(H, W, 2)


def table_geom(world_to_cam: np.ndarray, s: RenderSettings) -> Geom:
    """The table top: a square at z = 0, subdivided so the texture has vertices to ride on."""
    n = 8
    g = np.linspace(-s.table_size_m / 2, s.table_size_m / 2, n + 1)
    x, y = np.meshgrid(g, g)
    V = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], -1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    F = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)])
    C = np.tile(np.asarray(s.table_color, float), (len(V), 1))
    return Geom("table", transform(world_to_cam, V), F, C, V, texture_amplitude=s.table_texture_amplitude,
                seed=7)


def frame_geoms(sd: SynthDemo, t: int, s: RenderSettings, hand_cache: dict) -> list[Geom]:
    """The moving meshes of frame ``t`` in the camera frame: the objects at their poses and the hands."""
    wc = np.asarray(sd.camera.world_to_cam, float)
    geoms = []
    for k, obj in enumerate(sd.objects):
        T = wc @ sd.poses[obj.name][t]
        geoms.append(Geom(obj.name, transform(T, obj.vertices), np.asarray(obj.faces), np.asarray(obj.colors),
                          np.asarray(obj.vertices), mask_id=k + 1, texture_amplitude=s.texture_amplitude,
                          seed=101 + k))
    for hand, joints in sd.hands.items():
        j = joints[t]
        if not np.isfinite(j).all():
            continue
        from .hands import hand_mesh
        V, F, C = hand_mesh(j)
        rest = hand_cache.setdefault(hand, V)   # texture coordinates: where the skin was in the first frame
        tex = rest if len(rest) == len(V) else V
        geoms.append(Geom(hand, transform(wc, V), np.asarray(F), np.asarray(C), tex,
                          hand_id=1 if hand == "left_hand" else 2,
                          texture_amplitude=s.hand_texture_amplitude, seed=11))
    return geoms


@dataclass
class Frame:
    """One rendered frame."""

    rgb: np.ndarray          # (H, W, 3) uint8
    depth: np.ndarray        # (H, W) float32 metres, NaN = no surface
    mask: np.ndarray         # (H, W) uint8 object ids (0 background, i = objects[i-1])
    hand_mask: np.ndarray    # (H, W) uint8: 1 left hand, 2 right hand
    flow: np.ndarray | None  # (H, W, 2) float32 to the next frame (None for the last frame)


def render_demo(sd: SynthDemo, width: int = 640, height: int = 480, settings: RenderSettings = RenderSettings(),
                with_flow: bool = True):
    """Yield a :class:`Frame` for every frame of ``sd``.

    The camera is fixed, so the table is rendered once; per frame only the moving meshes (objects, hands) are
    ray-cast, inside the rectangle their vertices project to, and drawn where they are nearer than the table.
    """
    K = scaled_K(sd.camera, width, height)
    caster = Raycaster(K, width, height)
    wc = np.asarray(sd.camera.world_to_cam, float)
    light = wc[:3, :3] @ np.asarray(settings.light_dir, float)
    light /= np.linalg.norm(light)
    static = FrameMeshes([table_geom(wc, settings)])
    s_hits = caster.cast(static)
    s_rgb, _ = shade_flow(s_hits, static, None, K, light, settings)
    s_flow = np.repeat(np.where(np.isfinite(s_hits.depth), 0.0, np.nan)[..., None], 2, -1).astype(np.float32)
    cache: dict = {}
    meshes = FrameMeshes(frame_geoms(sd, 0, settings, cache))
    for t in range(sd.T):
        nxt = FrameMeshes(frame_geoms(sd, t + 1, settings, cache)) if t + 1 < sd.T else None
        u0, u1, v0, v1 = caster.region(meshes.V)
        hits = caster.cast(meshes, (u0, u1, v0, v1))
        rgb, f = shade_flow(hits, meshes, nxt if with_flow else None, K, light, settings)
        win = (slice(v0, v1), slice(u0, u1))
        front = (hits.geom >= 0) & ~(hits.depth >= s_hits.depth[win])  # NaN-safe: no table behind = in front
        out = Frame(s_rgb.copy(), s_hits.depth.copy(), np.zeros((height, width), np.uint8),
                    np.zeros((height, width), np.uint8), s_flow.copy() if f is not None else None)
        out.rgb[win][front] = rgb[front]
        out.depth[win][front] = hits.depth[front]
        out.mask[win][front] = meshes.mask_ids[hits.geom[front]]
        out.hand_mask[win][front] = meshes.hand_ids[hits.geom[front]]
        if f is not None:
            out.flow[win][front] = f[front]
        yield out
        meshes = nxt

