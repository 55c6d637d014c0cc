"""One VMP evaluator: the controller's roll-out equals the learner's evaluation, via points honoured."""
import numpy as np
import pytest

from bikvil_controller.vmp import VMPEval as ControllerVMP
from bikvil_controller.vmp_table import FastVMP, ShapeTable
from bikvil_learner import vmp as learner_vmp
from bikvil_proto import decode, encode
from bikvil_proto.model import VMP
from bikvil_shared import vmp as shared_vmp


def learned_vmp(D=3, seed=0) -> VMP:
    """A VMP the learner fits on noisy curved demos, then adapted through two via points (sent over the wire)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, 60)[:, None]
    demos = [np.hstack([t, np.sin(np.pi * t) * 0.1, t ** 2][:D]) + rng.normal(0, 0.002, (60, D)) for _ in range(5)]
    m = learner_vmp.fit_vmp(demos, [2.0] * 5)
    m = learner_vmp.adapt(m, via=[(0.7, [0.35, 0.12, 0.05][:D]), (0.3, [0.7, 0.04, 0.5][:D])])
    return decode(encode(m), VMP)


def by_hand(m: VMP, s: np.ndarray, start, goal) -> np.ndarray:
    """The formula of bikvil_proto.model.VMP written out: h through (s_j, y_j − f(s_j)), plus f."""
    c, w = np.asarray(m.centres), m.weights.to_numpy()
    psi = lambda x: np.exp(-(np.asarray(x, float)[:, None] - c) ** 2 / (2 * m.width ** 2))  # noqa: E731
    f = lambda x: (psi(x) / psi(x).sum(1, keepdims=True)) @ w  # noqa: E731
    anchors = sorted([(0.0, np.asarray(goal, float)), (1.0, np.asarray(start, float))]
                     + [(v[0], np.asarray(v[1:])) for v in m.via_points])
    ss = np.array([a for a, _ in anchors])
    hv = np.stack([y for _, y in anchors]) - f(ss)
    return np.stack([np.interp(s, ss, hv[:, k]) for k in range(hv.shape[1])], 1) + f(s)


@pytest.mark.parametrize("D", [3, 2])
def test_controller_rollout_equals_learner_evaluation(D):
    m = learned_vmp(D)
    assert len(m.via_points) == 2
    s = np.linspace(1.0, 0.0, 401)
    learner_y = learner_vmp.evaluate(m, s)
    np.testing.assert_allclose(learner_y, by_hand(m, s, m.start, m.goal), atol=1e-12)
    ctrl = ControllerVMP(m, m.start, m.goal)
    np.testing.assert_allclose(np.stack([ctrl(x) for x in s]), learner_y, atol=1e-12)
    fast = FastVMP(ShapeTable(m, D), np.asarray(m.start), np.asarray(m.goal))
    np.testing.assert_allclose(np.stack([fast.eval(x)[0] for x in s]), learner_y, atol=1e-6)
    for v in m.via_points:                                # through every via point, start and goal exactly
        np.testing.assert_allclose(ctrl(v[0]), v[1:], atol=1e-12)
    np.testing.assert_allclose(ctrl(1.0), m.start, atol=1e-12)
    np.testing.assert_allclose(ctrl(0.0), m.goal, atol=1e-12)


def test_new_start_and_goal_keep_via_points_and_derivative():
    m = learned_vmp()
    start, goal = np.array([0.1, -0.2, 0.3]), np.array([0.9, 0.2, 0.4])
    s = np.linspace(1.0, 0.0, 201)
    y = shared_vmp.evaluate(m, s, start, goal)
    np.testing.assert_allclose(y, by_hand(m, s, start, goal), atol=1e-12)
    fast = FastVMP(ShapeTable(m, 3), start, goal)
    np.testing.assert_allclose(np.stack([fast.eval(x)[0] for x in s]), y, atol=1e-6)
    ev = ControllerVMP(m, start, goal)
    for x in (0.95, 0.5, 0.1):                            # away from the kinks at the via points
        fd = (ev(x + 1e-6) - ev(x - 1e-6)) / 2e-6
        np.testing.assert_allclose(ev.ds(x), fd, atol=1e-5)
        np.testing.assert_allclose(fast.eval(x)[1], fd, atol=1e-3)


def test_without_via_points_the_line_formula_holds():
    m = learned_vmp()
    m.via_points = []
    ev, s = ControllerVMP(m), np.linspace(0, 1, 11)
    f0, f1 = ev.shape(0.0)[0], ev.shape(1.0)[0]
    line = np.asarray(m.goal) + (np.asarray(m.start) - np.asarray(m.goal)) * s[:, None]
    np.testing.assert_allclose(ev.evaluate(s), line + ev.shape(s) - (f0 * (1 - s[:, None]) + f1 * s[:, None]),
                               atol=1e-12)


def test_bad_vmps_refused():
    m = learned_vmp()
    with pytest.raises(shared_vmp.VMPError, match="columns"):
        ControllerVMP(m, [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(shared_vmp.VMPError, match="needs a start and a goal"):
        ControllerVMP(None)
    lin = ControllerVMP(None, [0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(lin(0.25), [0.75, 1.5, 2.25])
