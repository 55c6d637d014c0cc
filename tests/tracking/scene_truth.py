"""Ground truth for scene perception tests and bench/bench_scene.py: references from the first demo's frame 0,
the keypoint error on a new instance, and whether a cluster is the true object."""
from __future__ import annotations

import numpy as np

from bikvil_synth.snapshot import base_from_world, first_frame_points
from bikvil_synth.world import generate_one
from bikvil_tracking.pipeline import CanonicalRef

TASK = "place_spoon_1"


def refs_and_points(task: str = TASK, seed: int = 0):
    """(demo 0, object → CanonicalRef of its candidate points seen in frame 0, object → all its points), camera
    frame of demo 0."""
    sd0 = generate_one(task, 0, seed)
    ff = first_frame_points(sd0)
    refs = {o.name: CanonicalRef(o.name, o.category, ff[o.name][0][ff[o.name][1]].astype(np.float32), None,
                                 f"{task}/demo_000", ff[o.name][2]) for o in sd0.objects}
    return sd0, refs, {n: ff[n][0] for n in refs}


def objects_of(sd):
    return [(o.name, o.category) for o in sd.objects]


def kp_error(found, snap, inst, pose_world) -> float:
    """Median keypoint error (m), the best over turns that map the instance onto itself (a round plate's
    turn is not observable)."""
    from bikvil_shared.geometry import rotation_about
    from scipy.spatial import cKDTree

    V = np.asarray(inst.vertices, float)
    c = np.r_[V[:, :2].mean(axis=0), 0.0]
    tree, T = cKDTree(V), base_from_world() @ pose_world
    B = snap.base_from_camera
    kp = found.keypoints_cam @ B[:3, :3].T + B[:3, 3]
    best = np.inf
    for a in np.deg2rad(np.arange(0, 360, 3)):
        Rz = rotation_about([0, 0, 1], a)
        if a > 0 and tree.query((V - c) @ Rz.T + c)[0].mean() > 0.002:
            continue
        X = ((np.asarray(inst.points, float) - c) @ Rz.T + c) @ T[:3, :3].T + T[:3, 3]
        best = min(best, float(np.median(np.linalg.norm(kp - X, axis=1))))
    return best


def on_true_object(p, name, snap, objs) -> bool:
    """The cluster chosen for ``name`` is mostly the true object's pixels."""
    m = p.masks[p.found[name].cluster]
    k = [o.name for o in objs].index(name) + 1
    return (snap.mask[m] == k).mean() > 0.8
