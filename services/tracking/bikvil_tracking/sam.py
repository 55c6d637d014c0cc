"""Segment Anything plug-in: refines depth-cluster masks when a local SAM checkpoint is configured.

No weights can be downloaded; the user points ``BIKVIL_TRACKING_SAM_CHECKPOINT`` at a checkpoint file of the
package ``segment_anything`` (pip install segment-anything). Each object's depth-cluster mask gives SAM a box
and its centroid as prompt; SAM's best mask replaces the cluster.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


class SamUnavailable(RuntimeError):
    """SAM is configured but cannot run; the message says what is missing."""


class SamMasks:
    def __init__(self, checkpoint: str, model_type: str = "vit_b"):
        path = Path(checkpoint)
        if not path.is_file():
            raise SamUnavailable(f"SAM checkpoint {path} does not exist (BIKVIL_TRACKING_SAM_CHECKPOINT)")
        try:
            from segment_anything import SamPredictor, sam_model_registry
        except ImportError:
            raise SamUnavailable("SAM checkpoint configured but the package segment_anything is not installed "
                                 "(pip install segment-anything)") from None
        if model_type not in sam_model_registry:
            raise SamUnavailable(f"SAM model type {model_type!r} unknown; use one of {sorted(sam_model_registry)}")
        try:
            model = sam_model_registry[model_type](checkpoint=str(path))
        except Exception as e:
            raise SamUnavailable(f"SAM checkpoint {path} does not load as {model_type}: {e}") from None
        self.predictor = SamPredictor(model.eval())

    def refine(self, rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Object ids (H, W) uint8 with each labelled object's mask replaced by SAM's."""
        self.predictor.set_image(rgb)
        out = np.zeros_like(labels)
        for i in np.unique(labels[labels > 0]):
            v, u = np.nonzero(labels == i)
            box = np.array([u.min(), v.min(), u.max(), v.max()], dtype=np.float32)
            pt = np.array([[u.mean(), v.mean()]], dtype=np.float32)
            masks, scores, _ = self.predictor.predict(point_coords=pt, point_labels=np.array([1]), box=box,
                                                      multimask_output=True)
            out[masks[int(np.argmax(scores))] & (out == 0)] = i
        return out
