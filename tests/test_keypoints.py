"""Moving a perceived model's keypoints onto the objects of a new synthetic scene (pure, files in tmp)."""
import numpy as np

from bikvil_cli.keypoints import on_instance, perceived_keypoints
from bikvil_shared.geometry import rotation_about


def test_canonical_points_go_to_the_object_frame_by_the_first_demos_true_pose(tmp_path):
    rng = np.random.default_rng(0)
    body = rng.uniform(-0.05, 0.05, (30, 3))                      # keypoints in the object's frame
    R, t = rotation_about([0.3, 1.0, 0.2], 0.7), np.array([0.1, -0.05, 0.8])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    poses = np.repeat(np.eye(4)[None], 5, axis=0)
    poses[2] = T                                                  # the segment starts at frame 2
    (tmp_path / "bundles").mkdir()
    np.savez(tmp_path / "bundles" / "demo_000.truth.npz", **{"poses_cam/spoon": poses, "segment": np.array([2, 5])})
    (tmp_path / "bundles" / "demo_000.zip").write_bytes(b"")
    canon = tmp_path / "data" / "tracking" / "canonical" / "task"
    canon.mkdir(parents=True)
    np.savez(canon / "spoon.npz", canonical=(body @ R.T + t).astype(np.float32), source=np.array("task/abc123"))
    np.savez(canon / "plate.npz", canonical=body.astype(np.float32), source=np.array("task/other"))   # not ours
    kp = perceived_keypoints(tmp_path / "data", "task", ["abc123"], [tmp_path / "bundles" / "demo_000.zip"])
    assert set(kp) == {"spoon"}
    np.testing.assert_allclose(kp["spoon"], body, atol=1e-6)


def test_keypoints_snap_to_the_nearest_vertex_of_another_instance():
    vertices = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.1, 0]])
    got = on_instance(np.array([[0.09, 0.01, 0.0], [0.01, 0.02, 0.0]]), vertices)
    np.testing.assert_allclose(got, [[0.1, 0, 0], [0, 0, 0]])
