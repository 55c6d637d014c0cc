"""Where a perceived model's keypoints lie on the objects of a new synthetic scene.

A model learned from videos names its keypoints by the candidate points tracking fixed on the task's first demo
(``BIKVIL_DATA_DIR/tracking/canonical/<task>/<object>.npz``: camera frame of that demo's first frame). In a real
new scene, tracking finds the same physical points again; in the main job's simulated new scene we do what it
would do, with the synthetic world's ground truth: each canonical point is taken into the object's own frame by
the first demo's true object pose, x_obj = Rᵀ (x_cam − t), and snapped to the nearest vertex of the new object
instance (another shape of the same category, whose frame has the same meaning).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree


def perceived_keypoints(data_dir: Path, task: str, ids: list[str], bundles: list[Path]) -> dict[str, np.ndarray]:
    """object → (P, 3) keypoints in the object's frame, for every object whose canonical points tracking fixed
    on one of ``bundles`` (uploaded as ``ids``, same order; their ``<demo>.truth.npz`` beside them)."""
    out: dict[str, np.ndarray] = {}
    root = Path(data_dir) / "tracking" / "canonical" / task
    for path in sorted(root.glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            X = z["canonical"].astype(np.float64)
            source = str(z["source"]).split("/")[-1]
        if source not in ids:
            continue
        bundle = bundles[ids.index(source)]
        truth = bundle.with_name(bundle.name.split(".")[0] + ".truth.npz")
        obj = path.stem
        with np.load(truth, allow_pickle=False) as t:
            if f"poses_cam/{obj}" not in t.files:
                continue
            T = t[f"poses_cam/{obj}"][int(t["segment"][0])]
        out[obj] = (X - T[:3, 3]) @ T[:3, :3]
    return out


def on_instance(points_obj: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Each point (P, 3) moved to its nearest vertex of another instance (V, 3), both in the object frame."""
    _, j = cKDTree(vertices).query(points_obj)
    return vertices[j].astype(np.float64)
