"""Principal Constraint Estimation on synthetic end positions of each constraint type."""
import numpy as np

from bikvil_learner import pme
from bikvil_learner.pce import classify, clusters, estimate, pca
from bikvil_learner.settings import PCESettings

S = 0.2   # slave scale (m)


def _ends(kind, N, seed=0):
    """End positions (N, 3) of one keypoint in one frame, of the given constraint kind."""
    rng = np.random.default_rng(seed)
    c = np.array([0.05, -0.02, 0.1])
    if kind == "p2p":
        return c + rng.normal(0, 0.002, (N, 3))
    if kind == "p2l":
        return c + np.outer(rng.uniform(-0.15, 0.15, N), [1, 1, 0]) / np.sqrt(2) + rng.normal(0, 0.0005, (N, 3))
    if kind == "p2P":
        return c + np.c_[rng.uniform(-0.15, 0.15, (N, 2)), rng.normal(0, 0.0005, N)]
    if kind == "p2c":
        a = np.linspace(0, np.pi, N)
        return c + 0.15 * np.c_[np.cos(a), np.sin(a), 0.5 * np.sin(a) ** 2] + rng.normal(0, 0.0005, (N, 3))
    return c + rng.uniform(-0.3, 0.3, (N, 3))                             # free


def _local(kind, N, P=6, F=3):
    """(F, N, P, 3): every slave point of kind ``kind`` in frame 0, free elsewhere."""
    out = np.stack([np.stack([_ends("free", N, 10 * f + p) for p in range(P)], axis=1) for f in range(F)])
    for p in range(P):
        out[0, :, p] = _ends(kind, N, p)
    return out


def test_pca_spreads_match_construction():
    mean, lam, axes = pca(_ends("p2l", 40)[None])
    assert np.sqrt(lam[0, 0]) > 0.05 and np.sqrt(lam[0, 1]) < 0.002
    assert abs(abs(axes[0, :, 0] @ np.array([1, 1, 0]) / np.sqrt(2)) - 1) < 1e-3


def test_classify_each_pca_type():
    st = PCESettings()
    for kind in ("p2p", "p2l", "p2P"):
        _, lam, _ = pca(_ends(kind, 8)[None])
        m = classify(np.sqrt(lam) / S, 8, st)
        assert [t for t in ("p2p", "p2l", "p2P") if m[t][0]] == [kind]
    _, lam, _ = pca(_ends("free", 8)[None])
    assert not any(v[0] for v in classify(np.sqrt(lam) / S, 8, st).values())


def test_minimum_demos_per_type():
    st = PCESettings()
    _, lam, _ = pca(_ends("p2P", 4)[None])
    assert not classify(np.sqrt(lam) / S, 4, st)["p2P"][0]              # p2P needs 5
    _, lam, _ = pca(_ends("p2p", 2)[None])
    assert not classify(np.sqrt(lam) / S, 2, st)["p2p"][0]              # p2p needs 3


def test_estimate_selects_one_keypoint_per_cluster_and_type_in_the_right_frame():
    canon = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.3, 0, 0], [0.31, 0, 0], [0.32, 0, 0]], float)
    assert len(set(clusters(canon, 0.4 * 0.2))) == 2
    for kind in ("p2p", "p2l", "p2P"):
        found = estimate(_local(kind, 8), canon, S, 0.3)
        assert sorted(f.type for f in found) == [kind, kind], kind
        assert all(f.frame == 0 for f in found)
        assert {f.keypoint // 3 for f in found} == {0, 1}                # one per cluster
    f = estimate(_local("p2p", 8), canon, S, 0.3)[0]
    assert np.allclose(f.geometry["target"], [0.05, -0.02, 0.1], atol=0.005) and f.priority == 0
    g = estimate(_local("p2P", 8), canon, S, 0.3)[0]
    assert abs(abs(g.geometry["normal"][2]) - 1) < 1e-2 and g.priority == 1


def test_p2p_kept_when_the_slave_does_not_vary_at_all():
    """No 'no variation' skip rule: a slave placed identically every time keeps its p2p."""
    local = np.broadcast_to(_ends("p2p", 6)[None, :, None, :], (2, 6, 5, 3)).copy()
    found = estimate(local, np.random.default_rng(0).uniform(0, 0.01, (5, 3)), S, 0.3)
    assert [f.type for f in found] == ["p2p"]


def test_p2c_by_principal_curve_with_enough_demos():
    canon = np.zeros((1, 3))
    found = estimate(_local("p2c", 12, P=1, F=1), canon, S, 0.3, fit_curve=pme.fit_curve)
    assert [f.type for f in found] == ["p2c"]
    assert np.asarray(found[0].geometry["curve"]).shape[1] == 3 and found[0].priority == 2
    assert estimate(_local("p2c", 6, P=1, F=1), canon, S, 0.3, fit_curve=pme.fit_curve) == []   # needs 8
