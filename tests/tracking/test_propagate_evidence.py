"""What counts as evidence of a propagated object's pose: the depth of its own surface, not the table a thin
object lies on, not the fingers holding it (toy tabletop of scene.py, exact depth)."""
import numpy as np
import pytest

from bikvil_tracking.flow import DISFlow, PairFlows
from bikvil_tracking.propagate import MaskPropagator
from bikvil_tracking.settings import TrackingSettings

from .scene import Box, camera, render, texture


@pytest.fixture(scope="module")
def spoon():
    """A still 8 mm thin textured strip on the table (a spoon seen from above), two frames."""
    T = 2
    b = Box("spoon", (0.12, 0.03), 0.008, np.tile([0.0, 0.0, 0.3], (T, 1)), texture(5, 32, 1.0))
    cam = camera(320, 240, f=300.0)
    rgb, depth, _ = render([b], cam, T)
    s = TrackingSettings()
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    return MaskPropagator(rgb, depth, K, ["spoon"], PairFlows(rgb, DISFlow()), s.masks, s.lift)


def test_a_thin_object_slid_over_the_table_is_not_where_the_table_is(spoon):
    p = spoon
    model = p.models[0]
    slid = model + [0.0, 0.06, 0.0]                       # 6 cm aside on the table: its depth there is the table's
    none = np.zeros(p.ids[0].shape, bool)
    table = p.table_pixels(1)
    assert table.mean() > 0.9 and not table[p.ids[0] == 1].any()
    # without the table left out, the slid strip fits the depth as well as the true one (8 mm < the tolerance)
    assert p._score(1, slid, none) >= 0.8 * p._score(1, model, none)
    excl = p._not_evidence(0, p.ids[0], table, none)
    assert p._score(1, model, excl) > 0.5 * (p.ids[0] == 1).sum()         # its own surface is
    assert p._score(1, slid, excl) <= 0                  # the table is no evidence: the slid strip has none


def test_skin_is_no_evidence_for_an_object_that_does_not_look_like_skin(spoon):
    p = spoon
    skin = np.zeros(p.ids[0].shape, bool)
    skin[100:140, 150:170] = True
    none = np.zeros_like(skin)
    assert p._not_evidence(0, p.ids[0], none, skin)[skin].all()
    p.skin_like[0] = True                                 # a wooden spoon: only depth tells hand from it
    try:
        assert not p._not_evidence(0, p.ids[0], none, skin).any()
    finally:
        p.skin_like[0] = False


def test_a_flat_mat_stays_put_while_a_tray_slides_over_it_past_a_hand_that_holds_neither():
    """A 3 mm mat (all of it at table height: its depth is no evidence) under a 4 cm tray sliding 3 cm over it,
    a hand's keypoints beside the tray, within the contact distance of both but hiding neither: no prior decides,
    the tray follows its own depth and flow, the mat stays where it is and its pose rules its points."""
    T = 7
    x = np.linspace(-0.03, 0.0, T)
    tray = Box("tray", (0.08, 0.06), 0.04, np.c_[x, np.zeros(T), np.zeros(T)], texture(3, 64, 1.0))
    mat = Box("mat", (0.24, 0.16), 0.003, np.tile([0.0, 0.0, 0.0], (T, 1)), texture(8, 64, 1.0))
    cam = camera(320, 240, f=300.0)
    rgb, depth, _ = render([tray, mat], cam, T)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    rng = np.random.default_rng(0)
    J = np.stack([np.array([xt + 0.055, 0.0, 0.58]) + rng.normal(0, 0.003, (21, 3)) for xt in x])   # (T, 21, 3)
    s = TrackingSettings()
    p = MaskPropagator(rgb, depth, K, ["tray", "mat"], PairFlows(rgb, DISFlow()), s.masks, s.lift,
                       hands={"right_hand": J})
    for t in range(1, T):
        p.step(t)
    assert p.flat == [False, True]
    mats = [c[1] for c in p.contacts[1:]]
    assert all(c.holder is None and not c.untouched for c in mats), mats   # neither held nor free
    R, tr = p.poses[1]
    assert np.allclose(R, np.eye(3)) and np.allclose(tr, 0.0)              # the mat did not move at all
    assert all(d[1] for d in p.decided[1:])                              # and its pose rules its points
    assert abs(p.poses[0][1][0] - 0.03) < 0.004                          # the tray followed its 3 cm slide


def _strip_propagator(recapture_below: float) -> MaskPropagator:
    T = 2
    b = Box("spoon", (0.12, 0.03), 0.008, np.tile([0.0, 0.0, 0.3], (T, 1)), texture(5, 32, 1.0))
    cam = camera(320, 240, f=300.0)
    rgb, depth, _ = render([b], cam, T)
    s = TrackingSettings()
    s.masks.prop_recapture_below = recapture_below
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    return MaskPropagator(rgb, depth, K, ["spoon"], PairFlows(rgb, DISFlow()), s.masks, s.lift)


@pytest.mark.parametrize("recapture_below", [0.15, 0.0])
def test_a_lost_object_is_registered_again_onto_the_depth_around_it(recapture_below):
    """A strip whose pose drifted 4 cm off (as when a hand carried it, unseen, past every candidate motion): at
    the next frame no candidate fits its depth, so its model is registered onto the unexplained depth within
    prop_recapture_radius_m and it is back where it lies; with the recapture off it stays lost."""
    p = _strip_propagator(recapture_below)
    p.poses[0] = (np.eye(3), np.array([0.0, 0.04, 0.0]))        # lost: 4 cm beside itself
    p.step(1)
    off = float(np.linalg.norm(p.poses[0][1]))
    if recapture_below:
        assert off < 0.003, off
        assert (p.ids[1] == 1).sum() > 0.8 * (p.ids[0] == 1).sum()      # its mask is whole again
    else:
        assert off > 0.035, off


def test_recapture_leaves_an_object_that_is_where_its_depth_says_alone():
    """Tracked right (its candidates fit its depth), the recapture is not tried: the pose stays exactly."""
    p = _strip_propagator(0.15)
    called = []
    p._recapture = lambda *a: called.append(a)
    p.step(1)
    assert not called
    R, tr = p.poses[0]
    assert np.allclose(R, np.eye(3)) and np.allclose(tr, 0.0)
