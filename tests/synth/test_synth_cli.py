"""``bikvil synth``: listing, writing ground-truth trajectories, and clear errors for bad input."""
from __future__ import annotations

import json
import sys

import pytest
import typer
from typer.testing import CliRunner

from bikvil_shared import trajectory
from bikvil_synth import cli, world


@pytest.fixture()
def app():
    a = typer.Typer()
    cli.register(a)

    @a.command("noop")  # a second command keeps typer from collapsing the group into one command
    def noop() -> None:
        pass
    return a


def run(app, *args):
    return CliRunner().invoke(app, list(args))


def test_list_names_every_task(app):
    r = run(app, "synth", "--list")
    assert r.exit_code == 0, r.output
    for t in world.TASKS:
        assert t in r.output
    assert "tightly_coupled_symmetric" in r.output


def test_writes_trajectories_that_load(app, tmp_path):
    r = run(app, "synth", "place_spoon_1", "--demos", "2", "--out", str(tmp_path), "--seed", "3",
            "--trajectories-only")
    assert r.exit_code == 0, r.output
    files = sorted(tmp_path.glob("*.npz"))
    assert [f.name for f in files] == ["demo_000.npz", "demo_001.npz"]
    d = trajectory.load(files[0])
    assert d.task == "place_spoon_1" and set(d.points) == {"spoon", "plate"}
    facts = json.loads((tmp_path / "demo_000.truth.json").read_text())
    assert facts["task"] == "place_spoon_1" and "spoon_head_final" in facts["truth"]
    # same seed, same bytes
    again = tmp_path / "again"
    run(app, "synth", "place_spoon_1", "--demos", "1", "--out", str(again), "--seed", "3", "--trajectories-only")
    assert trajectory.load(again / "demo_000.npz").points["spoon"].tobytes() == d.points["spoon"].tobytes()


@pytest.mark.parametrize("args, message", [
    (["synth", "pour_tea", "--out", "x"], "unknown task 'pour_tea'"),
    (["synth", "pour_water", "--demos", "0", "--out", "x"], "--demos must be at least 1"),
    (["synth", "pour_water"], "--out DIR is required"),
    (["synth"], "give a TASK"),
])
def test_bad_input_is_one_clear_error(app, tmp_path, args, message):
    args = [str(tmp_path / a) if a == "x" else a for a in args]
    r = run(app, *args)
    assert r.exit_code == cli.BAD_INPUT
    assert message in r.output and "Traceback" not in r.output


def test_out_must_be_a_folder(app, tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    r = run(app, "synth", "pour_water", "--out", str(f), "--trajectories-only")
    assert r.exit_code == cli.BAD_INPUT and "not a folder" in r.output


def test_missing_renderer_is_reported_clearly(app, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bikvil_synth.render", None)  # makes the import fail
    monkeypatch.setitem(sys.modules, "bikvil_synth.bundle_writer", None)   # (which imports the renderer)
    r = run(app, "synth", "pour_water", "--demos", "1", "--out", str(tmp_path))
    assert r.exit_code == cli.BAD_INPUT
    assert "bikvil_synth.render is not available" in r.output and "--trajectories-only" in r.output
