"""The CPU ray-cast renderer: depth, masks and optical flow against known geometry; bundle round trips."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bikvil_shared.bundle import open_bundle
from bikvil_synth.bundle_writer import write_bundle
from bikvil_synth.multiview import look_at
from bikvil_synth.render import render_demo
from bikvil_synth.scene import Camera, ObjectInstance, SynthDemo

W, H = 160, 120
BOX = np.array([0.10, 0.08, 0.12])  # box size x, y, z; object frame origin at the bottom centre


def box_mesh(size, n=4):
    """A closed box (each face an n×n grid) resting on z = 0, with a colour gradient."""
    sx, sy, sz = np.asarray(size, float)
    lo, hi = np.array([-sx / 2, -sy / 2, 0.0]), np.array([sx / 2, sy / 2, sz])
    V, F = [], []
    g = np.linspace(0, 1, n + 1)
    a, b = np.meshgrid(g, g)
    a, b = a.ravel(), b.ravel()
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)
    for axis in range(3):
        for side in (0, 1):
            u_ax, v_ax = [k for k in range(3) if k != axis]
            P = np.zeros((len(a), 3))
            P[:, axis] = hi[axis] if side else lo[axis]
            P[:, u_ax] = lo[u_ax] + a * (hi[u_ax] - lo[u_ax])
            P[:, v_ax] = lo[v_ax] + b * (hi[v_ax] - lo[v_ax])
            off = sum(len(v) for v in V)
            V.append(P)
            F.append(np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]) + off)
    V = np.concatenate(V)
    C = np.clip(0.3 + 0.5 * (V - lo) / (hi - lo), 0, 1)
    return V, np.concatenate(F), C


def make_demo(T=3, eye=(0.55, 0.25, 0.45), motion=True, hands=None) -> SynthDemo:
    V, F, C = box_mesh(BOX)
    top = np.array([[0.0, 0.0, BOX[2]], [0.02, 0.01, BOX[2]], [-0.03, -0.02, BOX[2]]])  # on the top face
    obj = ObjectInstance("box", "cutboard", V, F, C, top, top.copy())
    poses = np.tile(np.eye(4), (T, 1, 1))
    if motion:
        for t in range(T):
            c, s = np.cos(0.05 * t), np.sin(0.05 * t)
            poses[t, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
            poses[t, :3, 3] = [0.01 * t, -0.005 * t, 0.002 * t]
    K = np.array([[140.0, 0, (W - 1) / 2], [0, 140.0, (H - 1) / 2], [0, 0, 1]])
    cam = Camera(W, H, K, look_at(np.array(eye), np.array([0.0, 0.0, 0.05])))
    return SynthDemo("pour_water", "test", "demo_000", 30.0, [obj], {"box": poses}, hands or {}, cam, (1, -1))


def backproject(depth, K):
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    return np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)


def test_table_plane_depth_is_camera_height():
    sd = make_demo(T=1, motion=False)
    sd.objects, sd.poses = [], {}
    sd.poses = {}
    # a camera 0.8 m above the table looking straight down
    wc = np.eye(4)
    wc[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    wc[:3, 3] = -wc[:3, :3] @ np.array([0.0, 0.0, 0.8])
    sd.camera = Camera(W, H, sd.camera.K, wc)
    sd.poses = {"none": np.eye(4)[None]}  # T = 1
    fr = next(render_demo(sd, W, H))
    assert np.allclose(fr.depth, 0.8, atol=1e-5)
    assert not fr.mask.any()
    assert fr.rgb.std() > 3  # the table is textured


def test_depth_matches_known_points_and_masks_match_object():
    sd = make_demo(T=2)
    frames = list(render_demo(sd, W, H))
    K, wc = sd.camera.K, sd.camera.world_to_cam
    for t, fr in enumerate(frames):
        Tc = wc @ sd.poses["box"][t]
        p = sd.objects[0].points @ Tc[:3, :3].T + Tc[:3, 3]
        u = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]
        v = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
        for k in range(len(p)):   # known top-face points: depth at their pixel is their camera z
            ui, vi = int(round(u[k])), int(round(v[k]))
            assert fr.mask[vi, ui] == 1
            assert abs(fr.depth[vi, ui] - p[k, 2]) < 5e-3      # within the slope of the face over 1/2 pixel
            # exactly: the ray through pixel (ui, vi) meets the top-face plane at the rendered depth
            n, p0 = Tc[:3, 2], Tc[:3, :3] @ [0, 0, BOX[2]] + Tc[:3, 3]
            d = np.linalg.solve(K, [ui, vi, 1.0])
            assert abs(fr.depth[vi, ui] - (n @ p0) / (n @ d)) < 1e-4
        X = backproject(fr.depth, K)
        obj = (X - Tc[:3, 3]) @ Tc[:3, :3]          # camera → object frame
        lo, hi = np.array([-BOX[0] / 2, -BOX[1] / 2, 0]), np.array([BOX[0] / 2, BOX[1] / 2, BOX[2]])
        inside = np.all((obj > lo - 1e-3) & (obj < hi + 1e-3), axis=-1)
        assert (fr.mask == 1).sum() > 200
        assert inside[fr.mask == 1].all()            # every object pixel lies on the box
        world = X @ np.linalg.inv(wc)[:3, :3].T + np.linalg.inv(wc)[:3, 3]
        bg = (fr.mask == 0) & np.isfinite(fr.depth)
        assert np.allclose(world[bg][:, 2], 0.0, atol=1e-4)  # everything else is the table


def test_flow_follows_rigid_motion():
    sd = make_demo(T=2)
    fr = next(render_demo(sd, W, H))
    K, wc = sd.camera.K, sd.camera.world_to_cam
    T0, T1 = wc @ sd.poses["box"][0], wc @ sd.poses["box"][1]
    M = T1 @ np.linalg.inv(T0)                       # camera-frame motion of the box
    X = backproject(fr.depth, K)[fr.mask == 1]
    Y = X @ M[:3, :3].T + M[:3, 3]
    v, u = np.nonzero(fr.mask == 1)
    pred = np.stack([K[0, 0] * Y[:, 0] / Y[:, 2] + K[0, 2] - u, K[1, 1] * Y[:, 1] / Y[:, 2] + K[1, 2] - v], -1)
    got = fr.flow[fr.mask == 1]
    assert np.abs(got).max() > 1.0                   # it moved visibly
    assert np.allclose(got, pred, atol=0.02)
    table = (fr.mask == 0) & np.isfinite(fr.depth)
    assert np.allclose(fr.flow[table], 0.0, atol=1e-3)  # the camera is fixed, the table does not move


def test_bundle_png_round_trip_and_truth(tmp_path):
    sd = make_demo(T=3)
    rendered = list(render_demo(sd, W, H))
    path = write_bundle(sd, tmp_path, fmt="dir", width=W, height=H, video=False)
    with open_bundle(path) as b:
        assert b.n_frames == 3 and b.meta.segment == (1, 3)
        assert b.meta.objects == [("box", "cutboard")]
        assert np.allclose(b.camera.K, sd.camera.K)
        for (i, rgb, depth, mask), fr in zip(b.frames(), rendered):
            assert np.array_equal(rgb, fr.rgb)
            assert np.array_equal(mask, fr.mask)
            both = np.isfinite(fr.depth)
            assert np.array_equal(np.isfinite(depth), both)
            assert np.abs(depth[both] - fr.depth[both]).max() <= 0.0005 + 1e-6   # mm quantisation
    truth = np.load(tmp_path / "demo_000.truth.npz")
    assert truth["flow"].shape == (2, H, W, 2)
    assert np.allclose(truth["poses/box"], sd.poses["box"])
    assert json.loads(str(truth["meta"]))["segment"] == [1, 3]
    assert np.allclose(truth["flow"][0][rendered[0].mask == 1], rendered[0].flow[rendered[0].mask == 1],
                       atol=0.02)


def test_bundle_zip_video_round_trip_is_close(tmp_path):
    sd = make_demo(T=4)
    rendered = list(render_demo(sd, W, H))
    path = write_bundle(sd, tmp_path, fmt="zip", width=W, height=H, video=True, with_flow=False)
    assert path.suffix == ".zip"
    with open_bundle(path.read_bytes()) as b:             # as an upload: bytes
        got = list(b.frames(0, 4, 2))
    assert [g[0] for g in got] == [0, 2]
    for (i, rgb, depth, mask) in got:
        fr = rendered[i]
        assert np.abs(rgb.astype(int) - fr.rgb.astype(int)).mean() < 3.0   # H.264 is lossy but close
        both = np.isfinite(fr.depth)
        assert np.abs(depth[both] - fr.depth[both]).max() <= 0.0005 + 1e-6  # FFV1 is lossless
        assert np.array_equal(mask, fr.mask)


def test_hands_are_rendered_and_exported(tmp_path):
    import bikvil_synth.hands as hands_mod
    wrist = np.eye(4)
    wrist[:3, 3] = [0.12, 0.12, 0.10]
    j = hands_mod.place("right_hand", wrist, 0.3)
    sd = make_demo(T=2, hands={"right_hand": np.stack([j, j + [0.0, 0.0, 0.01]])})
    fr = next(render_demo(sd, W, H))
    hand = fr.hand_mask == 2
    assert hand.sum() > 50 and not fr.mask[hand].any()
    assert np.nanmax(np.abs(fr.flow[hand])) > 0.3          # the hand moved up by 1 cm
    path = write_bundle(sd, tmp_path, fmt="dir", width=W, height=H, video=False, hands_npz=True)
    with open_bundle(path) as b:
        assert b.meta.hands == ["right_hand"]
        wc = sd.camera.world_to_cam
        assert np.allclose(b.hands["right_hand"][0], j @ wc[:3, :3].T + wc[:3, 3], atol=1e-5)


def test_scripted_demo_masks_agree_with_object_ids():
    import bikvil_synth.world as world
    from dataclasses import replace
    from scipy.spatial import cKDTree
    sd = world.generate("pour_water", 1, seed=3)[0]
    t0 = sd.T // 2
    sd = replace(sd, poses={k: v[t0:t0 + 2] for k, v in sd.poses.items()},
                 hands={k: v[t0:t0 + 2] for k, v in sd.hands.items()})
    w, h = 320, 240
    from bikvil_synth.render import scaled_K
    K, wc = scaled_K(sd.camera, w, h), sd.camera.world_to_cam
    for t, fr in enumerate(render_demo(sd, w, h, with_flow=False)):
        X = backproject(fr.depth, K)
        for oid, obj in enumerate(sd.objects, start=1):
            Tc = wc @ sd.poses[obj.name][t]
            p = obj.points @ Tc[:3, :3].T + Tc[:3, 3]
            u = np.round(K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]).astype(int)
            v = np.round(K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]).astype(int)
            ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            seen = np.zeros(len(p), bool)
            seen[ok] = np.abs(fr.depth[v[ok], u[ok]] - p[ok, 2]) < 0.003     # the point is what the pixel shows
            seen[ok] &= fr.hand_mask[v[ok], u[ok]] == 0                      # (not a finger touching it)
            assert seen.sum() > 10, obj.name
            assert np.mean(fr.mask[v[seen], u[seen]] == oid) > 0.95, obj.name
            # and every pixel labelled with this id lies on this object's surface
            pix = X[fr.mask == oid]
            local = (pix - Tc[:3, 3]) @ Tc[:3, :3]
            d, _ = cKDTree(obj.vertices).query(local)
            assert np.percentile(d, 99) < 0.015, (obj.name, np.percentile(d, 99))
