"""``bikvil learn`` / ``bikvil show``: exit codes, one-line errors for bad input, never a traceback."""
import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from bikvil_shared import trajectory
from learner.h4_demos import make_demos

from bikvil_learner import model_from_json
from bikvil_learner.cli import register


@pytest.fixture(scope="module")
def app():
    a = typer.Typer(add_completion=False)
    register(a)
    return a


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    for demo in make_demos(5):
        trajectory.save(demo, d / f"{demo.demo}.npz")
    return d


def run(app, *args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception   # never a traceback
    assert "Traceback" not in r.output
    return r


def test_learn_then_show(app, demo_dir, tmp_path):
    out = tmp_path / "model.json"
    r = run(app, "learn", demo_dir, "--out", out, "--quiet")
    assert r.exit_code == 0, r.output
    assert "learned place_spoon from 5 demos" in r.output
    data = json.loads(out.read_text())
    assert data["task"] == "place_spoon" and data["n_demos"] == 5
    assert {o["name"] for o in data["objects"]} >= {"plate", "spoon", "right_hand"}
    assert model_from_json(data).n_demos == 5
    r = run(app, "show", out, "--out", tmp_path / "g.svg")
    assert r.exit_code == 0 and (tmp_path / "g.svg").read_text().lstrip().startswith("<?xml")
    r = run(app, "show", out, "--constraints", "plate", "--out", tmp_path / "c.png")
    assert r.exit_code == 0 and (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    r = run(app, "show", out, "--constraints", "all", "--out", tmp_path / "all.png")
    assert r.exit_code == 0 and (tmp_path / "all_plate.png").exists()


def _err(r):
    lines = [ln for ln in r.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.output
    return lines[0]


def test_learn_bad_inputs(app, demo_dir, tmp_path):
    r = run(app, "learn", tmp_path / "missing", "--out", tmp_path / "m.json")
    assert r.exit_code == 2 and "no such directory" in _err(r)
    empty = tmp_path / "empty"
    empty.mkdir()
    r = run(app, "learn", empty)
    assert r.exit_code == 2 and "no *.npz" in _err(r)
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in demo_dir.glob("*.npz"):
        (bad / f.name).write_bytes(f.read_bytes())
    (bad / "zz_broken.npz").write_bytes(b"PK\x03\x04 not really a zip")
    r = run(app, "learn", bad, "--out", tmp_path / "m.json")
    assert r.exit_code == 2 and "zz_broken.npz" in _err(r) and "not a readable .npz" in _err(r)
    assert not (tmp_path / "m.json").exists()
    (bad / "zz_broken.npz").unlink()
    nan = make_demos(1, seed=3)[0]
    nan.demo = "zz_nan"
    arrays = dict(np.load(bad / "demo00.npz"))
    arrays["points/spoon"][2, 4, 1] = np.nan
    arrays["meta"] = np.array(json.dumps({"task": "place_spoon", "demo": "zz_nan"}))
    np.savez(bad / "zz_nan.npz", **arrays)
    r = run(app, "learn", bad, "--out", tmp_path / "m.json")
    assert r.exit_code == 2 and "zz_nan.npz: points/spoon" in _err(r) and "NaN" in _err(r)
    (bad / "zz_nan.npz").unlink()
    few = make_demos(1, seed=4, n_points=20)[0]
    few.demo = "zz_few"
    trajectory.save(few, bad / "zz_few.npz")                  # valid alone, but point counts differ
    r = run(app, "learn", bad, "--out", tmp_path / "m.json", "--quiet")
    assert r.exit_code == 2, r.output
    assert "points" in _err(r) or "spoon" in _err(r)


def test_show_bad_inputs(app, demo_dir, tmp_path):
    r = run(app, "show", tmp_path / "nope.json", "--out", tmp_path / "g.svg")
    assert r.exit_code == 2 and "no such file" in _err(r)
    (tmp_path / "x.json").write_text("{not json")
    r = run(app, "show", tmp_path / "x.json")
    assert r.exit_code == 2 and "not JSON" in _err(r)
    (tmp_path / "y.json").write_text('{"hello": 1}')
    r = run(app, "show", tmp_path / "y.json")
    assert r.exit_code == 2 and "not a bikvil task model" in _err(r)
    out = tmp_path / "m.json"
    assert run(app, "learn", demo_dir, "--out", out, "--quiet").exit_code == 0
    r = run(app, "show", out, "--constraints", "nothing", "--out", tmp_path / "c.png")
    assert r.exit_code == 2 and "masters: " in _err(r)
    r = run(app, "show", out, "--out", tmp_path / "g.txt")
    assert r.exit_code == 2 and ".svg, .png or .pdf" in _err(r)


def test_real_bikvil_command(demo_dir, tmp_path):
    """The installed ``bikvil`` command line carries learn and show (one process, as a user runs it)."""
    import subprocess
    import sys

    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "learn", str(demo_dir), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "show", str(out), "--out", str(tmp_path / "g.png")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and (tmp_path / "g.png").exists(), r.stderr
    r = subprocess.run([sys.executable, "-m", "bikvil_cli", "learn", str(tmp_path / "none")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"error: {tmp_path / 'none'}: no such directory"]
