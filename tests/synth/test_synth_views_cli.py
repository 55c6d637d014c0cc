"""`bikvil synth-views`: multi-view training renders from the command line; bad arguments give clear errors."""
import numpy as np
from typer.testing import CliRunner

import typer

from bikvil_synth.cli import register


def app():
    a = typer.Typer()
    register(a)
    return a


def test_synth_views_writes_views_and_refuses_bad_input(tmp_path):
    r = CliRunner().invoke(app(), ["synth-views", "cup", "--out", str(tmp_path), "--instances", "1", "--views", "2"])
    assert r.exit_code == 0, r.output
    views = sorted((tmp_path / "cup").glob("*/*.npz"))
    assert len(views) == 2
    v = np.load(views[0])
    assert v["rgb"].ndim == 3 and v["mask"].any()
    bad = CliRunner().invoke(app(), ["synth-views", "teapot", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "unknown category" in bad.output
