"""Scenes: keypoints from synthetic instances or explicit points; every bad field gets a clear error."""
import numpy as np
import pytest

from bikvil_proto import NDArray
from bikvil_proto.controller import DEFAULT_BASE_FROM_WORLD, Scene, SceneObject
from bikvil_controller.scene import SceneError, build_world

EYE = np.eye(4).ravel().tolist()


def test_synthetic_instance_keypoints_and_base_frame():
    import bikvil_shared.objects  # noqa: F401
    from bikvil_shared.objects import make_instance

    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.0]
    w = build_world(Scene(objects=[SceneObject(name="cup", category="cup", pose=T.ravel().tolist(), instance_seed=7)]))
    inst = make_instance("cup", np.random.default_rng(7), "cup")
    o = w.objects["cup"]
    assert np.allclose(o.points, inst.points)  # same correspondence as the learner saw
    base = np.asarray(DEFAULT_BASE_FROM_WORLD).reshape(4, 4)
    assert np.allclose(o.pose, base @ T)
    assert np.allclose(o.grasp_point, inst.anchors["handle"])  # a cup is taken at its handle by default
    assert o.world_points()[:, 2].min() == pytest.approx(0.8, abs=0.01)  # on the table, 0.8 m high


def test_explicit_points_and_scale():
    pts = np.random.default_rng(0).normal(size=(20, 3)) * 0.05
    w = build_world(Scene(objects=[SceneObject(name="a", category="box", pose=EYE, scale=2.0,
                                               points=NDArray.from_numpy(pts), grasp_point=[0, 0, 0.1])],
                          base_from_world=EYE))
    assert np.allclose(w.objects["a"].points, 2 * pts) and np.allclose(w.objects["a"].grasp_point, [0, 0, 0.1])


@pytest.mark.parametrize("obj,base,match", [
    (dict(pose=[1.0] * 15, instance_seed=1), EYE, r"objects\[0\].*pose must be 16"),
    (dict(pose=(np.eye(4) * 2).ravel().tolist(), instance_seed=1), EYE, "not a rigid transform"),
    (dict(pose=EYE), EYE, "give points or instance_seed"),
    (dict(pose=EYE, points=NDArray.from_numpy(np.zeros((4, 2)))), EYE, r"points must be \(P ≥ 3, 3\)"),
    (dict(pose=EYE, points=NDArray(dtype="<f8", shape=[3, 3], data=b"123")), EYE, "bytes"),
    (dict(pose=EYE, instance_seed=1, category="unicorn"), EYE, "unicorn"),
    (dict(pose=EYE, instance_seed=1, scale=0.0), EYE, "scale must be > 0"),
    (dict(pose=EYE, instance_seed=1), [0.0] * 16, "base_from_world"),
])
def test_bad_scenes_are_refused_clearly(obj, base, match):
    kw = dict(name="x", category="cup")
    kw.update(obj)
    with pytest.raises(SceneError, match=match):
        build_world(Scene(objects=[SceneObject(**kw)], base_from_world=base))


def test_empty_and_duplicate():
    with pytest.raises(SceneError, match="empty"):
        build_world(Scene(objects=[]))
    o = SceneObject(name="x", category="cup", pose=EYE, instance_seed=1)
    with pytest.raises(SceneError, match="duplicate"):
        build_world(Scene(objects=[o, o]))
