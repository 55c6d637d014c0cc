"""Tier 1 end to end: `bikvil main-job` with `bikvil up` processes on loopback.

Rendered RGB-D bundles → HTTP upload → tracking + handpose → learner → model on the bus (a separate Zenoh
client) → controller reproduces by remote command; the MCAP recording holds the model.
"""
import json
import subprocess
import sys

import pytest

from bikvil_recorder.mcapio import read

pytest.importorskip("bikvil_synth.render")


def test_main_job_end_to_end(tmp_path):
    out = tmp_path / "job"
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "main-job", "--demos", "4", "--no-video",
                        "--out", str(out), "--timeout", "900"], capture_output=True, text=True, timeout=1500)
    log = r.stdout + r.stderr
    assert "Traceback" not in log, log[-3000:]
    assert r.returncode in (0, 1), log[-3000:]          # 1 = reproduction judged unsuccessful
    model = json.loads((out / "model.json").read_text())
    assert model["task"] == "place_spoon_1" and model["n_demos"] >= 2, log[-2000:]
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
