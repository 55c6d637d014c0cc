"""Render a scripted :class:`SynthDemo` into a demo bundle plus its ground-truth file.

``write_bundle(sd, out_dir)`` writes

- ``out_dir/<demo>/`` (or ``<demo>.zip``): the demo bundle of docs/bundle.md — meta.json (with the task segment and
  the hands present), camera.json, ``rgb.mp4`` + ``depth.mkv`` (``video=True``) or PNG folders, ``masks/``, and
  ``hands.npz`` (camera-frame joints, as an external hand tracker would give) when ``hands_npz=True``;
- ``out_dir/<demo>.truth.npz``: ``K``, ``world_to_cam``, ``poses/<object>`` (T, 4, 4) object→world,
  ``poses_cam/<object>`` object→camera, ``points_cam/<object>`` (T, P, 3) candidate points in the camera frame,
  ``hands/<hand>`` (T, 21, 3) world and ``hands_cam/<hand>`` camera frame, ``flow`` (T-1, H, W, 2) float16 pixels
  from frame t to t+1 (NaN where no surface), ``hand_mask`` (T, H, W) uint8 (1 left, 2 right), ``segment`` (2,)
  and ``meta`` (0-d JSON string, same as meta.json).
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from bikvil_shared.bundle_write import BundleWriter, VideoSettings

from .render import RenderSettings, render_demo, scaled_K, transform
from .scene import SynthDemo


def bundle_meta(sd: SynthDemo) -> dict:
    """meta.json for ``sd`` (segment end -1 resolved to the frame count)."""
    start, end = sd.segment
    end = sd.T if end is None or end < 0 else end
    return {"task": sd.task, "demo": sd.demo, "fps": float(sd.fps), "style": sd.style, "synthetic": True,
            "objects": [{"name": o.name, "category": o.category} for o in sd.objects],
            "segment": [int(start), int(end)], "hands": sorted(sd.hands)}


def camera_json(sd: SynthDemo, width: int, height: int) -> dict:
    K = scaled_K(sd.camera, width, height)
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
            "width": int(width), "height": int(height), "depth_scale": 0.001}


def truth_arrays(sd: SynthDemo, width: int, height: int) -> dict[str, np.ndarray]:
    """Geometric ground truth that does not need rendering."""
    wc = np.asarray(sd.camera.world_to_cam, float)
    out = {"K": scaled_K(sd.camera, width, height), "world_to_cam": wc}
    for o in sd.objects:
        P = np.asarray(sd.poses[o.name], float)
        out[f"poses/{o.name}"] = P
        Pc = wc @ P
        out[f"poses_cam/{o.name}"] = Pc
        out[f"points_cam/{o.name}"] = np.stack([transform(T, o.points) for T in Pc]).astype(np.float32)
    for h, j in sd.hands.items():
        out[f"hands/{h}"] = np.asarray(j, np.float32)
        out[f"hands_cam/{h}"] = transform(wc, np.asarray(j, float)).astype(np.float32)
    return out


def save_npz(path: Path, arrays: dict[str, np.ndarray], level: int = 1) -> None:
    """Like ``np.savez_compressed`` (readable by ``np.load``) but with a fast deflate level."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as z:
        for k, a in arrays.items():
            with z.open(k + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(a), allow_pickle=False)


def write_bundle(sd: SynthDemo, out_dir, fmt: str = "dir", width: int = 640, height: int = 480,
                 video: bool = True, hands_npz: bool = False, with_flow: bool = True,
                 settings: RenderSettings = RenderSettings(), video_settings: VideoSettings = VideoSettings(),
                 progress=None) -> Path:
    """Render ``sd`` and write its bundle and ``<demo>.truth.npz`` into ``out_dir``; returns the bundle path.

    ``progress(done, total)`` is called after every frame when given.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = bundle_meta(sd)
    truth = truth_arrays(sd, width, height)
    writer = BundleWriter(out_dir / sd.demo, meta, camera_json(sd, width, height), fmt=fmt, rgb_video=video,
                          depth_video=video, video=video_settings)
    T = sd.T
    flows = np.full((T - 1, height, width, 2), np.nan, np.float16) if with_flow and T > 1 else None
    hand_masks = np.zeros((T, height, width), np.uint8)
    for t, fr in enumerate(render_demo(sd, width, height, settings, with_flow=with_flow)):
        writer.add(fr.rgb, fr.depth, fr.mask)
        hand_masks[t] = fr.hand_mask
        if flows is not None and fr.flow is not None:
            flows[t] = fr.flow
        if progress:
            progress(t + 1, T)
    hands = {h: truth[f"hands_cam/{h}"] for h in sd.hands} if hands_npz else None
    path = writer.close(hands=hands)
    if flows is not None:
        truth["flow"] = flows
    truth["hand_mask"] = hand_masks
    truth["segment"] = np.array(meta["segment"])
    truth["meta"] = np.array(json.dumps(meta))
    save_npz(out_dir / f"{sd.demo}.truth.npz", truth)
    return path
