"""A bundle's PNG frames travel to perception as stored once decoded and checked (no re-encoding), and only
when they hold exactly what the bus carries; the pixels perception decodes are the same either way."""
from __future__ import annotations

import json

import cv2
import numpy as np

from bikvil_ingest import bundles, frames
from bikvil_shared.bundle import open_bundle

from .conftest import bundle_files, zip_bytes


def _batches(files: dict[str, bytes], max_width: int = 640, encoding: str = "png"):
    with open_bundle(zip_bytes(files)) as b:
        n = bundles.frame_count(b)
        p = frames.plan(n, bundles.fps(b), bundles.camera(b), 1, 300, max_width)
        return list(frames.batches("pour", "d0", p, bundles.iter_frames(b, n, 1, "d0.zip"),
                                   bundles.object_names(b), bundles.categories(b), [], 8, rgb_encoding=encoding))


def _decoded(fb):
    rgb = [cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_COLOR) for x in fb.rgb]
    depth = [cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_UNCHANGED) for x in fb.depth]
    masks = [cv2.imdecode(np.frombuffer(x, np.uint8), cv2.IMREAD_UNCHANGED) for x in fb.masks]
    return rgb, depth, masks


def test_stored_pngs_travel_as_they_are():
    files = bundle_files(n=3)
    (fb,) = _batches(files)
    assert fb.rgb == [files[f"rgb/{i:06d}.png"] for i in range(3)]
    assert fb.depth == [files[f"depth/{i:06d}.png"] for i in range(3)]
    assert fb.masks == [files[f"masks/{i:06d}.png"] for i in range(3)]


def test_frames_that_change_on_the_way_are_encoded_with_the_same_pixels():
    files = bundle_files(n=3)
    (same,) = _batches(files)
    ref_rgb, ref_depth, ref_masks = _decoded(same)
    # JPEG asked for: encoded, not the stored PNG
    (jp,) = _batches(files, encoding="jpeg")
    assert jp.rgb[0][:2] == b"\xff\xd8"
    assert all(np.array_equal(a, b) for a, b in zip(_decoded(jp)[1], ref_depth))
    # another depth unit (0.5 mm): the frame is encoded, its depth in mm
    half = dict(files)
    cam = json.loads(files["camera.json"])
    cam["depth_scale"] = 0.0005
    half["camera.json"] = json.dumps(cam).encode()
    (fb,) = _batches(half)
    _, depth, _ = _decoded(fb)
    assert fb.depth[0] != files["depth/000000.png"] and int(depth[0][0, 0]) == 400 and int(ref_depth[0][0, 0]) == 800
    # a grey colour image (one channel): encoded as 3-channel RGB
    grey = dict(files)
    for i in range(3):
        g = cv2.imdecode(np.frombuffer(files[f"rgb/{i:06d}.png"], np.uint8), cv2.IMREAD_GRAYSCALE)
        grey[f"rgb/{i:06d}.png"] = cv2.imencode(".png", g)[1].tobytes()
    (fb,) = _batches(grey)
    rgb, _, _ = _decoded(fb)
    assert fb.rgb[0] != grey["rgb/000000.png"] and rgb[0].shape == (48, 64, 3)
    # scaled down (max_width): everything encoded at the new size
    (small,) = _batches(files, max_width=32)
    rgb, depth, masks = _decoded(small)
    assert rgb[0].shape == (24, 32, 3) and depth[0].shape == (24, 32) and masks[0].shape == (24, 32)
    # without masks the frames still travel as stored
    (nm,) = _batches(bundle_files(n=3, masks=False))
    assert nm.masks == [] and nm.rgb[0] == bundle_files(n=3, masks=False)["rgb/000000.png"]
    # the encoded path gives the pixels the stored files hold
    enc = [frames.encode_frame(*_arrays(files, i), _camera(files)) for i in range(3)]
    for i, (r, d, m) in enumerate(enc):
        assert np.array_equal(cv2.imdecode(np.frombuffer(r, np.uint8), cv2.IMREAD_COLOR), ref_rgb[i])
        assert np.array_equal(cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_UNCHANGED), ref_depth[i])
        assert np.array_equal(cv2.imdecode(np.frombuffer(m, np.uint8), cv2.IMREAD_UNCHANGED), ref_masks[i])


def _arrays(files, i):
    with open_bundle(zip_bytes(files)) as b:
        _, rgb, depth, mask = next(b.frames(i, i + 1))
    return rgb, depth, mask


def _camera(files):
    with open_bundle(zip_bytes(files)) as b:
        return frames.plan(1, 10.0, bundles.camera(b), 1, 300, 640).camera
