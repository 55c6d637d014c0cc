"""A HandTracks message's keypoints as arrays, checked once for every service that takes them (tracking's
held-object prior, ingest's trajectory assembly)."""
from __future__ import annotations

import numpy as np

from bikvil_proto.perception import HandTracks

from .hand import N_JOINTS


def keypoints_of(msg: HandTracks) -> dict[str, np.ndarray]:
    """Per hand (T, 21, 3) float64 keypoints: camera frame (OpenCV axes), metres, NaN rows where not found, T the
    message's time stamps. ValueError naming the demo and hand when an array is not numeric, not (T, 21, 3), or
    holds ±inf."""
    where = f"HandTracks of {msg.task}/{msg.demo}"
    try:
        n_frames = int(np.asarray(msg.time.to_numpy()).reshape(-1).shape[0])
    except (ValueError, TypeError) as e:
        raise ValueError(f"{where}: time: not a numeric array ({e})") from None
    out = {}
    for name, arr in msg.hands.items():
        try:
            a = np.asarray(arr.to_numpy(), dtype=np.float64)
        except (ValueError, TypeError) as e:
            raise ValueError(f"{where}: hands/{name}: not a numeric array ({e})") from None
        if a.shape != (n_frames, N_JOINTS, 3):
            raise ValueError(f"{where}: hands/{name}: shape {a.shape}, expected ({n_frames}, {N_JOINTS}, 3) "
                             f"for its {n_frames} time stamps")
        if np.isinf(a).any():
            raise ValueError(f"{where}: hands/{name}: infinite keypoints (only finite values or NaN rows)")
        out[name] = a
    return out
