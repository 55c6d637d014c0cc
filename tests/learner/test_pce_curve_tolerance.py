"""p2c tolerance (PCESettings.curve_residual): an arc with the off-curve scatter of hand-held demos is a p2c,
and pouring learned from 10 demos gets the paper's p2p + p2c of the kettle in the cup frame (Fig. 1)."""
import numpy as np
import pytest

from bikvil_learner import pme
from bikvil_learner.pce import estimate
from bikvil_learner.settings import PCESettings

S = 0.25   # slave scale (m)


def _arc(N, scatter, seed=2):
    """End positions (F=1, N, P=1, 3): a quarter circle of radius 0.12 m with isotropic scatter (m)."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0.0, np.pi / 2, N)
    x = 0.12 * np.c_[np.cos(a), np.sin(a), np.zeros(N)] + rng.normal(0, scatter, (N, 3))
    return x[None, :, None, :]


def test_scattered_arc_is_a_p2c_but_a_blob_is_not():
    canon = np.zeros((1, 3))
    # 1 cm scatter: residual ≈ 0.05 s, above the p2S tolerance 0.02 s, below curve_residual 0.08 s
    found = estimate(_arc(10, 0.01), canon, S, 0.3, fit_curve=pme.fit_curve)
    assert [f.type for f in found] == ["p2c"]
    strict = PCESettings(curve_residual=0.02)
    assert estimate(_arc(10, 0.01), canon, S, 0.3, strict, fit_curve=pme.fit_curve) == []
    blob = np.random.default_rng(1).uniform(-0.1, 0.1, (1, 10, 1, 3))
    assert estimate(blob, canon, S, 0.3, fit_curve=pme.fit_curve) == []


def test_curve_tolerance_is_below_the_point_tolerance():
    st = PCESettings()
    assert st.manifold_residual <= st.curve_residual < st.p2p_spread


@pytest.mark.parametrize("n", [10])
def test_pour_water_kettle_gets_p2p_and_p2c_in_the_cup_frame(n):
    from bikvil_learner.learn import learn
    from bikvil_synth.truth import to_demo
    from bikvil_synth.world import generate

    m = learn([to_demo(sd) for sd in generate("pour_water", n, 0)])
    edges = {(e.master, e.slave): e for e in m.edges if e.kind == "constraint"}
    assert ("cup", "kettle") in edges and ("kettle", "cup") not in edges   # the cup is master (invariance)
    types = [c.type for c in edges[("cup", "kettle")].constraints]
    assert types[0] == "p2p" and "p2c" in types, types
    assert len({c.keypoint for c in edges[("cup", "kettle")].constraints}) >= 2
    assert [c.type for c in edges[("virtual_cup", "cup")].constraints] == ["pose"]
