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


def test_main_job_end_to_end(tmp_path):
    """6 place-spoon demos at 640×480 (the defaults). Perception must deliver at least 5 of them, the HMSR graph
    learned from them must be the one learned from the ground truth of the same demos, and the controller must
    place the spoon's head within 2 cm of the plate's centre in a new scene."""
    out = tmp_path / "job"
    r = _main_job(out)
    log = r.stdout + r.stderr
    assert "Traceback" not in log, log[-3000:]
    assert r.returncode in (0, 1), log[-3000:]          # 1 = reproduction judged unsuccessful
    model = json.loads((out / "model.json").read_text())
    assert model["task"] == "place_spoon_1" and model["n_demos"] >= 5, log[-2000:]
    names = {o["name"] for o in model["objects"]}
    assert {"spoon", "plate", "virtual_spoon", "virtual_plate"} <= names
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
    assert "recording:" in r.stdout and "success:" in r.stdout
    check = json.loads((out / "graph_check.json").read_text())
    assert len(check["demos_learned"]) >= 5 and check["equal"], check
    assert "graph: equal to the ground-truth graph" in r.stdout
    assert rep["success"] is True and rep["spoon_head_to_plate_centre_m"] < 0.02, rep
    assert "success:      True" in r.stdout
    _no_masks_uploaded(out)
    _perceived_scene(out, {"spoon", "plate"})
    assert "new scene: perceived" in r.stdout


@pytest.mark.slow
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
