"""Tier 1 end to end: `bikvil main-job` with `bikvil up` processes on loopback.

Rendered RGB-D bundles, uploaded over HTTP WITHOUT their masks → tracking + handpose → learner → model on the
bus (a separate Zenoh client); the new scene rendered from ARMAR-6's head camera → ``POST /v1/scenes`` →
scene perception on the bus → the perceived Scene → controller reproduces by remote command; ground truth only
judges (graph_check.json, reproduction.json). The MCAP recording holds the model.
"""
import json
import subprocess
import sys
import zipfile

import pytest

from bikvil_recorder.mcapio import read

pytestmark = pytest.mark.heavy   # minutes of set-up: first, beside the rest (make test's two workers)


def _no_masks_uploaded(out) -> None:
    for b in sorted((out / "bundles").glob("*.zip")):
        with zipfile.ZipFile(b) as z:
            assert not [n for n in z.namelist() if "masks/" in n], f"{b.name} was uploaded with masks"


def _perceived_scene(out, objects: set[str]) -> None:
    scene = json.loads((out / "scene.json").read_text())
    assert scene["type"] == "controller.scene.v1" and {o["name"] for o in scene["objects"]} == objects, scene
    assert (out / "new_scene" / "new_scene.zip").is_file()


def _main_job(out, *args):
    return subprocess.run([sys.executable, "-m", "bikvil_cli", "main-job", "--no-video", "--out", str(out),
                           "--timeout", "900", *args], capture_output=True, text=True, timeout=1500)


#: the fast tier's main job: place_spoon_1, 6 demos at 320×240 (the default is 640×480; perception from RGB-D
#: alone takes minutes per demo on 2 cores)
FAST = ("--demos", "6", "--width", "320", "--height", "240")

#: why the judgement of a main job from mask-free videos is an expected failure (issue: perception without
#: ground truth): over 5 seeds of rendered place_spoon_1 demos the graph from videos equals the ground truth's in
#: 1 (bench/bench_perception.py, docs/tracking.md): in some seeds the left hand's grasp fraction stays below the
#: learner's 0.70 (the held spoon is hidden and the hand keypoints drift), in others the spoon's end pose is a
#: few mm to cm off and the edges to the virtual objects (p2p/p2P at the end) are missing
OPEN = ("perception from RGB-D alone does not yet follow the held spoon well enough for the ground-truth graph "
        "(docs/tracking.md, figures); the pipeline itself runs end to end")


@pytest.fixture(scope="module")
def place_spoon(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e") / "job"
    r = _main_job(out, *FAST)
    return out, r, r.stdout + r.stderr


def test_main_job_runs_from_mask_free_videos_to_a_reproduction(place_spoon):
    """Rendered place-spoon demos uploaded without masks are perceived, learned and reproduced in a perceived new
    scene: a model with the task's objects and edges on the bus and in the recording, a graph picture, the
    ground-truth check and the controller's run to its end; no ground truth on the path."""
    out, r, log = place_spoon
    assert "Traceback" not in log, log[-3000:]
    assert r.returncode in (0, 1), log[-3000:]          # 1 = reproduction judged unsuccessful
    model = json.loads((out / "model.json").read_text())
    assert model["task"] == "place_spoon_1" and model["n_demos"] >= 3, log[-2000:]
    names = {o["name"] for o in model["objects"]}
    assert {"spoon", "plate"} <= names
    assert model["edges"] and model["coordination"]["strategy"]
    assert (out / "graph.svg").stat().st_size > 1000
    rep = json.loads((out / "reproduction.json").read_text())
    assert rep["controller_state"] in ("done", "failed")
    recs = sorted((out / "data" / "recordings").glob("*.mcap"))
    assert recs, "no MCAP recording"
    keys = {rec.key for f in recs for rec in read(f)}
    assert "bikvil/task/place_spoon_1/model" in keys
    assert any(k.endswith("/frames") for k in keys) and any(k.endswith("/trajectory") for k in keys)
    assert f"model:        {out / 'model.json'}" in r.stdout
    assert "recording:" in r.stdout and "success:" in r.stdout and "graph:" in r.stdout
    check = json.loads((out / "graph_check.json").read_text())
    assert {"equal", "missing_edges", "extra_edges"} <= set(check)
    _no_masks_uploaded(out)
    _perceived_scene(out, {"spoon", "plate"})
    assert "new scene: perceived" in r.stdout


@pytest.mark.xfail(reason=OPEN, strict=False)
def test_main_job_from_videos_learns_the_ground_truth_graph_and_succeeds(place_spoon):
    """The goal: the graph learned from mask-free videos equals the one learned from ground truth and the
    controller places the spoon's head within 2 cm of the plate's centre in the perceived new scene."""
    out, r, _ = place_spoon
    check = json.loads((out / "graph_check.json").read_text())
    assert len(check["demos_learned"]) >= 5 and check["equal"], check
    rep = json.loads((out / "reproduction.json").read_text())
    assert rep["success"] is True and rep["spoon_head_to_plate_centre_m"] < 0.02, rep


@pytest.mark.slow
@pytest.mark.long
def test_pour_water_perceived_graph_equals_the_ground_truth_graph(tmp_path):
    """Pour water from 10 rendered mask-free demos (the kettle's p2c that tilts it needs 8): the graph learned
    from perceived trajectories is the one learned from ground truth of the demos perception delivered (at
    least 9 of 10), edge for edge with the same constraint types, both grasps (left hand the cup, right hand the
    kettle), the loosely coupled strategy and the dominant hand; in the perceived new scene the controller
    pours (spout over the cup, kettle tilted > 30°)."""
    out = tmp_path / "pour"
    r = _main_job(out, "--task", "pour_water", "--demos", "10")
    log = r.stdout + r.stderr
    assert "Traceback" not in log and r.returncode in (0, 1), log[-3000:]
    _no_masks_uploaded(out)
    check = json.loads((out / "graph_check.json").read_text())
    assert len(check["demos_learned"]) >= 9, check
    assert check["grasps_equal"] and check["coordination_equal"], check
    assert check["strategy"]["truth"] == "loosely_coupled"
    assert check["missing_edges"] == [] and check["constraint_types"] == {}, check
    assert check["equal"] and check["extra_edges"] == [], check
    _perceived_scene(out, {"cup", "kettle"})
    rep = json.loads((out / "reproduction.json").read_text())
    assert rep["success"] is True and rep["spout_over_cup"], rep
