"""The main job's new scene: rendered from ARMAR-6's head camera, perceived by scene perception, judged by ground truth.

Nothing of the synthetic world's ground truth reaches the controller: the snapshot (RGB-D + the head camera's
pose in the base frame) goes to ``POST /v1/scenes`` on ingest, which asks scene perception on the bus; the
Scene it answers (poses in the robot base frame, the model's keypoints on the objects) is what the controller
gets. Ground truth only judges, in the synthetic world (:mod:`bikvil_synth.judge`).
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

#: the new scene is demo index NEW_SCENE_INDEX of the synthetic world (never one of the uploaded demos)
NEW_SCENE_INDEX = 1000


def strip_masks(bundle: Path) -> Path:
    """Remove the ``masks/`` folder from a bundle zip in place (a real recording has no masks)."""
    tmp = bundle.with_suffix(".nomasks.tmp")
    with zipfile.ZipFile(bundle) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zout:
        for item in zin.infolist():
            parts = item.filename.split("/")
            if "masks" in parts[:-1]:
                continue
            zout.writestr(item, zin.read(item.filename))
    tmp.replace(bundle)
    return bundle


def snapshot(task: str, seed: int, out: Path, width: int, height: int, **kw):
    """Render the new scene from the head camera and write it as a one-frame bundle: (path, Snapshot, SynthDemo)."""
    from bikvil_synth.snapshot import render_snapshot, write_snapshot
    from bikvil_synth.world import generate_one

    sd = generate_one(task, NEW_SCENE_INDEX, seed)
    snap = render_snapshot(sd, width=width, height=height, **kw)
    return write_snapshot(snap, out, "new_scene"), snap, sd


def perceive_http(url: str, task: str, path: Path, token: str = "", timeout: float = 180.0):
    """POST the snapshot bundle to ``/v1/scenes``; the answered Scene (RuntimeError with the reason if refused)."""
    import httpx
    import msgspec

    from bikvil_proto.controller import Scene

    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with open(path, "rb") as f:
        r = httpx.post(f"{url}/v1/scenes", data={"task": task}, files={"file": (path.name, f)}, headers=headers,
                       timeout=timeout)
    if r.status_code >= 400:
        raise RuntimeError(f"scene perception refused the new scene ({r.status_code}): {r.text}")
    return msgspec.convert(r.json(), Scene)


def world_for_video(scene, sd):
    """The controller's world of the perceived scene with each object's true mesh and anchors put into the
    perceived object frame (so MuJoCo's physics and pictures show the real objects)."""
    from bikvil_controller.scene import build_world
    from bikvil_shared.objects import _DIRECTIONS as DIRECTIONS
    from bikvil_synth.snapshot import base_from_world

    world = build_world(scene)
    Bw = base_from_world()
    insts = {o.name: o for o in sd.objects}
    for name, o in world.objects.items():
        if name not in insts:
            continue
        T = np.linalg.inv(np.asarray(o.pose, float)) @ Bw @ np.asarray(sd.poses[name][0], float)
        o.mesh_vertices = np.asarray(insts[name].vertices, float) @ T[:3, :3].T + T[:3, 3]
        o.anchors = {k: T[:3, :3] @ np.asarray(v, float) + (0.0 if k in DIRECTIONS else T[:3, 3])
                     for k, v in insts[name].anchors.items()}
    return world
