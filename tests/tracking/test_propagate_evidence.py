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
