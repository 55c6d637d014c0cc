"""Fixtures: a small synthetic demo rendered as a PNG bundle, its frames, and the real Azure Kinect file."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
KINECT = ROOT / "tests" / "data" / "azure-kinect" / "recording.mkv"


@pytest.fixture(scope="session")
def synth_demo(tmp_path_factory):
    """(bundle path, frames [(rgb, depth m)], K, fps, meta) of a rendered place_spoon demo, 96×72, PNG frames,
    only its task segment (so a recording of it is the task)."""
    import json

    from bikvil_shared.bundle import open_bundle
    from bikvil_synth.bundle_writer import write_bundle
    from bikvil_synth.world import generate_one

    out = tmp_path_factory.mktemp("synth")
    sd = generate_one("place_spoon_1", 0, seed=0)
    path = write_bundle(sd, out, fmt="zip", width=96, height=72, video=False, with_flow=False)
    with open_bundle(path) as b:
        s, e = b.meta.segment
        frames = [(rgb, depth) for _i, rgb, depth, _m in b.frames(s, e)]
        meta = json.loads(b.store.read("meta.json"))
        K, fps = b.camera.K, b.meta.fps
    return path, frames, K, fps, meta
