"""Procedural categorical objects: sizes, resting frame, determinism, shape variation, correspondence."""
from __future__ import annotations

import numpy as np
import pytest

from bikvil_shared.objects import CATEGORIES, N_POINTS, canonical_instance, make_instance, spec

#: plausible real-world size (largest extent, metres) per category
SIZE = {"cup": (0.08, 0.14), "glass": (0.09, 0.15), "beer_bottle": (0.2, 0.27), "kettle": (0.18, 0.32),
        "plate": (0.19, 0.27), "pan": (0.3, 0.45), "spoon": (0.14, 0.2), "serving_tray": (0.39, 0.52),
        "tablemat": (0.39, 0.47), "potmat": (0.16, 0.22), "cutboard": (0.29, 0.39), "banana": (0.15, 0.25),
        "sponge": (0.08, 0.12)}


def surface_distance(o) -> np.ndarray:
    o3d = pytest.importorskip("open3d")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(o.vertices.astype(np.float32)), o3d.core.Tensor(o.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(o.points.astype(np.float32))).numpy()


def test_every_category_listed():
    assert set(CATEGORIES) == set(SIZE)


@pytest.mark.parametrize("category", CATEGORIES)
def test_instance_is_a_valid_coloured_mesh_resting_on_z0(category):
    o = make_instance(category, np.random.default_rng(5), "x")
    V, F, C = o.vertices, o.faces, o.colors
    assert V.ndim == 2 and V.shape[1] == 3 and np.all(np.isfinite(V))
    assert F.dtype.kind == "i" and F.min() >= 0 and F.max() < len(V)
    assert C.shape == V.shape and C.min() >= 0 and C.max() <= 1
    assert abs(V[:, 2].min()) < 1e-9, "the object must rest on z = 0"
    assert o.points.shape == (N_POINTS, 3) and o.canonical.shape == (N_POINTS, 3)
    assert o.points[:, 2].min() > -1e-9
    lo, hi = SIZE[category]
    assert lo <= o.extent.max() <= hi, f"{category} size {o.extent}"
    # bottom centre: the xy origin lies within the footprint's bounding box, near its middle
    mid = 0.5 * (V[:, :2].min(0) + V[:, :2].max(0))
    assert np.all(np.abs(mid) < 0.35 * o.extent[:2] + 1e-3)
    # candidate points lie on the mesh surface (within the tessellation error of curved patches)
    assert surface_distance(o).max() < 0.004
    assert o.parts and all(len(ix) > 0 and ix.max() < N_POINTS for ix in o.parts.values())


@pytest.mark.parametrize("category", CATEGORIES)
def test_deterministic_and_varied(category):
    a = make_instance(category, np.random.default_rng(1), "a")
    b = make_instance(category, np.random.default_rng(1), "b")
    c = make_instance(category, np.random.default_rng(2), "c")
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert np.abs(a.points - c.points).max() > 2e-3, "different seeds must give different shapes"
    np.testing.assert_array_equal(a.canonical, c.canonical)
    np.testing.assert_allclose(canonical_instance(category).points, a.canonical, atol=1e-12)


@pytest.mark.parametrize("category", CATEGORIES)
def test_correspondence_across_instances(category):
    """Point i is the same part: in box-normalised coordinates the instances' points nearly coincide."""
    insts = [make_instance(category, np.random.default_rng(k), "o") for k in range(4)]

    def norm(o):
        lo, hi = o.vertices.min(0), o.vertices.max(0)
        return (o.points - lo) / np.maximum(hi - lo, 1e-3)
    ref = norm(insts[0])
    for o in insts[1:]:
        d = np.linalg.norm(norm(o) - ref, axis=1)
        assert np.median(d) < 0.08 and d.max() < 0.35, f"{category}: correspondence drifts ({d.max():.2f})"
    for o in insts[1:]:
        for k, ix in o.parts.items():
            np.testing.assert_array_equal(ix, insts[0].parts[k])


def test_named_parts_sit_where_their_names_say():
    k = make_instance("kettle", np.random.default_rng(3), "kettle")
    spout = k.points[k.parts["spout"]]
    assert np.linalg.norm(spout - k.anchors["spout_tip"], axis=1).max() < 0.06
    cup = make_instance("cup", np.random.default_rng(3), "cup")
    assert np.all(cup.points[cup.parts["rim"], 2] > 0.85 * cup.params["height"])
    assert np.all(np.linalg.norm(cup.points[cup.parts["centre"], :2], axis=1) < cup.params["radius"])
    sp = make_instance("spoon", np.random.default_rng(3), "spoon")
    head = sp.points[sp.parts["head"]]
    assert np.linalg.norm(head.mean(0)[:2] - sp.anchors["head_centre"][:2]) < 0.01
    pl = make_instance("plate", np.random.default_rng(3), "plate")
    assert np.linalg.norm(pl.points[pl.parts["centre"], :2], axis=1).max() < 0.04
    tray = make_instance("serving_tray", np.random.default_rng(3), "serving_tray")
    assert np.all(tray.points[tray.parts["handle_left"], 0] < 0) and np.all(tray.points[tray.parts["handle_right"], 0] > 0)


def test_unknown_category_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown object category 'mug'.*cup"):
        make_instance("mug", np.random.default_rng(0))
    with pytest.raises(ValueError, match="known"):
        spec("")
