"""A demo bundle (zip or directory, see docs/bundle.md) read straight into :class:`DemoFrames`.

For tools and tests that track a bundle without the bus (``bikvil track``); the service gets FrameBatches.
"""
from __future__ import annotations

import numpy as np

from bikvil_proto.perception import CameraInfo
from bikvil_shared.bundle import open_bundle

from .frames import DemoFrames, check_frames


def frames_from_bundle(source, start: int | None = None, stop: int | None = None, step: int = 1) -> DemoFrames:
    """Frames ``start:stop:step`` of the bundle (default: its task segment); unknown depth (NaN) becomes 0."""
    with open_bundle(source) as b:
        m, c = b.meta, b.camera
        s0, s1 = m.segment
        start = s0 if start is None else start
        stop = s1 if stop is None else stop
        rgb, depth, masks = [], [], []
        for _, im, d, mk in b.frames(start, stop, step):
            rgb.append(im)
            depth.append(np.nan_to_num(d, nan=0.0).astype(np.float32))
            masks.append(mk)
    f = DemoFrames(task=m.task, demo=m.demo, fps=m.fps / step,
                   camera=CameraInfo(width=c.width, height=c.height, fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy,
                                     depth_scale=c.depth_scale),
                   objects=[name for name, _ in m.objects], categories=m.categories, rgb=np.stack(rgb),
                   depth=np.stack(depth), masks=None if masks[0] is None else np.stack(masks).astype(np.uint8))
    check_frames(f)
    return f
