"""docs/graphs/make.py redraws the graphs of the paper's task styles (here: one task, into a temp folder)."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_make_graphs_for_one_task(tmp_path):
    import bikvil_synth.world  # noqa: F401
    spec = importlib.util.spec_from_file_location("make_graphs", ROOT / "docs" / "graphs" / "make.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["place_serving_tray", "--demos", "3", "--out", str(tmp_path)]) == 0
    svg = (tmp_path / "place_serving_tray.svg").read_text()
    assert "<svg" in svg and "serving" in svg
    index = (tmp_path / "index.md").read_text()
    assert "| place_serving_tray | [place_serving_tray.svg]" in index
