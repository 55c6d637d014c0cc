"""Make the handpose test fixture with the synthetic renderer (run with the MAIN environment):

    .venv/bin/python tests/handpose/make_fixture.py [TASK] [DEMO_INDEX] [FIRST] [N] [STRIDE]

Writes ``tests/handpose/data/<task>.frames.msgpack`` (one FrameBatch of N frames, 640×480, RGB as JPEG, depth
16-bit PNG, object masks) and ``<task>.truth.npz`` (``hands_cam/<hand>`` (N, 21, 3) metres camera frame,
``K``, ``indices``). The handpose environment cannot render (no open3d), so the fixture is committed.
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from bikvil_proto import encode
from bikvil_proto.perception import CameraInfo, FrameBatch
from bikvil_synth.bundle_writer import truth_arrays
from bikvil_synth.render import render_demo
from bikvil_synth.world import generate_one

OUT = Path(__file__).resolve().parent / "data"


def main(task: str = "place_spoon_1", demo: int = 0, first: int = 8, n: int = 16, stride: int = 2) -> None:
    sd = generate_one(task, demo, seed=0)
    idx = list(range(first, min(first + n * stride, sd.T), stride))
    rgb, depth, masks = [], [], []
    for t, fr in enumerate(render_demo(sd, 640, 480, with_flow=False)):
        if t in idx:
            rgb.append(cv2.imencode(".jpg", fr.rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes())
            d = np.nan_to_num(fr.depth, nan=0.0) * 1000.0
            depth.append(cv2.imencode(".png", np.clip(np.rint(d), 0, 65535).astype(np.uint16))[1].tobytes())
            masks.append(cv2.imencode(".png", fr.mask.astype(np.uint8))[1].tobytes())
        if t >= idx[-1]:
            break
    tr = truth_arrays(sd, 640, 480)
    K = tr["K"]
    cam = CameraInfo(width=640, height=480, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
                     cy=float(K[1, 2]), depth_scale=0.001)
    fb = FrameBatch(task=task, demo=sd.demo, first=0, total=len(idx), fps=sd.fps / stride, camera=cam,
                    objects=[o.name for o in sd.objects], rgb=rgb, depth=depth, rgb_encoding="jpeg", masks=masks,
                    categories={o.name: o.category for o in sd.objects}, hands=sorted(sd.hands))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{task}.frames.msgpack").write_bytes(encode(fb))
    np.savez_compressed(OUT / f"{task}.truth.npz", K=K, indices=np.array(idx),
                        **{k: v[idx] for k, v in tr.items() if k.startswith("hands_cam/")})
    print(f"wrote {OUT}/{task}.* ({len(idx)} frames)")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*(a if i == 0 else int(a) for i, a in enumerate(args)))
