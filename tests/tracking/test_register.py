"""Cross-demo registration without descriptors (bikvil_tracking.register): partial views of two instances of a
category, seen by two cameras; the object's turn on the table must be found."""
import numpy as np
import pytest

from bikvil_shared.geometry import rotation_about
from bikvil_shared.objects import make_instance
from bikvil_synth.tasks.base import look_at
from bikvil_tracking.lift import icp
from bikvil_tracking.masks import table_normal
from bikvil_tracking.register import footprint_axis, register, table_frame
from bikvil_tracking.settings import DonSettings, LiftSettings, MaskSettings

Z = np.array([0.0, 0.0, 1.0])


def seen(X_world: np.ndarray, W: np.ndarray, pixel: float = 0.004) -> np.ndarray:
    """Camera-frame points of ``X_world`` that are nearest the camera on their ray (a coarse z-buffer)."""
    Xc = X_world @ W[:3, :3].T + W[:3, 3]
    ray = np.round(Xc[:, :2] / Xc[:, 2:] / pixel).astype(int)
    order = np.argsort(Xc[:, 2])
    _, first = np.unique(ray[order], axis=0, return_index=True)
    return Xc[order[first]]


def surface(inst, rng, n=20000) -> np.ndarray:
    """Points sampled uniformly on the instance's triangles (object frame)."""
    v, f = inst.vertices, inst.faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    k = rng.choice(len(f), n, p=area / area.sum())
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)[:, None]
    return (1 - s) * a[k] + s * (1 - r2[:, None]) * b[k] + s * r2[:, None] * c[k]


def scene(category: str, yaw0: float, yaw1: float, seed: int = 0):
    """Demo 0 and demo 1 views of two instances of ``category``: (src, up0, dst, up1, true rotation 0→1)."""
    rng = np.random.default_rng(seed)
    out = []
    for yaw, eye, inst_seed in ((yaw0, [0.05, -0.55, 0.45], 1), (yaw1, [-0.08, -0.5, 0.52], 2)):
        inst = make_instance(category, np.random.default_rng(inst_seed))
        R = rotation_about(Z, yaw)
        X = surface(inst, rng) @ R.T + [0.1, 0.05, 0.0]
        W = look_at(np.array(eye, float), np.array([0.1, 0.05, 0.05]))
        out.append((seen(X, W), W[:3, :3] @ Z, W[:3, :3] @ R))
    (src, up0, A), (dst, up1, B) = out
    return src, up0, dst, up1, B @ A.T   # camera-0 object axes → camera-1 object axes


def angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_a_kettle_turned_on_the_table_is_turned_back():
    src, up0, dst, up1, R_true = scene("kettle", np.pi, np.pi + 0.5)
    R, _ = register(src, up0, dst, up1, LiftSettings(), DonSettings())
    assert angle_deg(R @ R_true.T) < 4.0
    # plain ICP keeps the visible sides overlapping and misses most of the turn
    R_icp, _ = icp(src, dst, LiftSettings())
    assert angle_deg(R_icp @ R_true.T) > 3 * angle_deg(R @ R_true.T)


def test_the_kettle_is_not_registered_back_to_front():
    src, up0, dst, up1, R_true = scene("kettle", np.pi, np.pi - 0.3, seed=3)
    R, t = register(src, up0, dst, up1, LiftSettings(), DonSettings())
    assert angle_deg(R @ R_true.T) < 4.0
    d = np.linalg.norm((src @ R.T + t).mean(axis=0) - dst.mean(axis=0))
    assert d < 0.03


def test_a_round_cup_has_no_axis_and_falls_back_to_icp():
    src, up0, dst, up1, _ = scene("cup", 0.0, 0.6)
    A = table_frame(up0)
    assert footprint_axis(((src - src.mean(0)) @ A.T)[:, :2], DonSettings().fallback_axis_ratio) is None
    R, t = register(src, up0, dst, up1, LiftSettings(), DonSettings())
    R_icp, t_icp = icp(src, dst, LiftSettings())
    assert np.allclose(R, R_icp) and np.allclose(t, t_icp)


def test_without_a_table_normal_or_with_the_axis_off_it_is_plain_icp():
    src, up0, dst, up1, _ = scene("kettle", np.pi, np.pi + 0.5)
    R_icp, t_icp = icp(src, dst, LiftSettings())
    for args in ((None, up1, DonSettings()), (up0, None, DonSettings()), (up0, up1, DonSettings(fallback_axis_ratio=0))):
        R, t = register(src, args[0], dst, args[1], LiftSettings(), args[2])
        assert np.allclose(R, R_icp) and np.allclose(t, t_icp)


def test_footprint_axis_of_an_elongated_and_a_round_footprint():
    rng = np.random.default_rng(0)
    phi = rng.uniform(0, 2 * np.pi, 4000)
    disc = np.stack([np.cos(phi), np.sin(phi)], 1) * np.sqrt(rng.random(4000))[:, None]
    c, s = np.cos(0.7), np.sin(0.7)
    turn = np.array([[c, -s], [s, c]])
    assert footprint_axis((disc * [0.12, 0.04]) @ turn.T, 1.3) == pytest.approx(0.7, abs=0.03)
    assert footprint_axis(disc * 0.05, 1.3) is None
    box = rng.uniform(-1, 1, (4000, 2))
    assert footprint_axis((box * [0.1, 0.04]) @ turn.T, 1.0, q=0.0) is None    # its two diagonals tie
    assert footprint_axis((box * [0.12, 0.01]) @ turn.T, 1.3) == pytest.approx(0.7, abs=0.03)  # a thin bar
    pts = disc * [0.12, 0.04]
    assert footprint_axis(pts[:5], 1.3) is None  # too few points to tell


def test_table_frame_is_a_rotation_with_the_normal_as_z():
    for up in ([0, -0.8, -0.6], [1.0, 0, 0], [0.1, -0.2, -0.97]):
        A = table_frame(np.array(up))
        assert np.allclose(A @ A.T, np.eye(3), atol=1e-12) and np.linalg.det(A) == pytest.approx(1.0)
        assert np.allclose(A[2], np.array(up) / np.linalg.norm(up))


def test_table_normal_of_a_tilted_table():
    H, W, fx = 120, 160, 150.0
    K = np.array([[fx, 0, 79.5], [0, fx, 59.5], [0, 0, 1]])
    n_true = np.array([0.0, -0.6, -0.8])                        # points to the camera
    v, u = np.mgrid[0:H, 0:W]
    rays = np.stack([(u - K[0, 2]) / fx, (v - K[1, 2]) / fx, np.ones_like(u, float)], -1)
    depth = (0.5 / -(rays @ n_true)).astype(np.float32)           # plane n·X = −0.5
    bg = np.ones((H, W), bool)
    bg[40:80, 60:100] = False
    depth[40:80, 60:100] = 0.3                                    # an object in front: not used
    n = table_normal(depth, K, bg, MaskSettings())
    assert np.allclose(n, n_true, atol=1e-3)
    assert table_normal(depth, K, np.zeros((H, W), bool), MaskSettings()) is None


def test_instance_scale_follows_the_footprint_beyond_the_dead_band_and_within_the_range():
    """A plate 25 % wider than the first demo's gets its points spread over all of it (S = 1.25 along the table,
    the height ratio along the normal); 5 % is partial-view noise (identity); 60 % is clipped to the range."""
    from bikvil_tracking.register import instance_scale

    rng = np.random.default_rng(0)
    up = np.array([0.0, 0.0, -1.0])                              # a camera looking straight down (z into the table)
    disc = np.c_[rng.uniform(-1, 1, (4000, 2)), np.zeros(4000)]
    disc = disc[np.linalg.norm(disc[:, :2], axis=1) <= 1.0]
    plate = disc * [0.12, 0.12, 0.0] + [0.0, 0.0, 0.6]
    plate[:, 2] -= rng.uniform(0.0, 0.02, len(plate))           # 2 cm tall
    for k, want in ((1.25, 1.25), (1.05, 1.0), (1.6, 1.3)):
        big = (plate - plate.mean(0)) * k + plate.mean(0)
        S = instance_scale(plate, up, big, up, scale_range=0.3, dead_band=0.1)
        A = table_frame(up)
        D = A @ S @ A.T
        assert np.allclose(D[:2, :2], np.eye(2) * want, atol=0.02), (k, D)
        assert D[2, 2] == pytest.approx(1.0) if want == 1.0 else 1.0 < D[2, 2] <= want + 0.01   # heights (+5 mm)
    assert np.allclose(instance_scale(plate, up, plate * 1.25, up, scale_range=0.0), np.eye(3))   # off
    assert np.allclose(instance_scale(plate, None, plate, up, scale_range=0.3), np.eye(3))        # no table
