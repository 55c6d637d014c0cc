"""The durable demo store: survives a restart, dedupes by content, skips corrupt files, writes atomically."""
import os

import numpy as np
import pytest

from bikvil_proto.model import Coordination, TaskModel, TaskModelUpdate
from bikvil_shared.trajectory import TrajectoryError
from learner.h4_demos import make_demos

from bikvil_learner.store import DemoStore, atomic_write, content_hash


def test_add_reload_and_dedupe(tmp_path):
    ds = make_demos(3)
    st = DemoStore(tmp_path)
    assert [st.add(d).status for d in ds] == ["new", "new", "new"]
    copy = make_demos(1)[0]
    copy.demo = "other_name"
    r = st.add(copy)
    assert r.status == "duplicate" and r.duplicate_of == "demo00"
    changed = make_demos(1, seed=5)[0]                    # same name, new content: replaces
    assert st.add(changed).status == "replaced"
    assert len(list((tmp_path / "place_spoon" / "history").glob("demo00-*.npz"))) == 1   # old version kept
    again = DemoStore(tmp_path)
    assert again.load() == ["place_spoon"]
    assert again.names("place_spoon") == ["demo00", "demo01", "demo02"]
    got = again.demos("place_spoon")[0]
    assert np.array_equal(got.points["spoon"], changed.points["spoon"])
    assert content_hash(got) == content_hash(changed) == again.sha256("place_spoon", "demo00")
    assert again.problems == []
    assert not list(tmp_path.rglob("*.tmp"))             # no temporary files left behind


def test_corrupt_files_are_reported_and_skipped(tmp_path):
    st = DemoStore(tmp_path)
    for d in make_demos(2):
        st.add(d)
    demos_dir = tmp_path / "place_spoon" / "demos"
    (demos_dir / "demo01.npz").write_bytes(b"\x00garbage")                    # torn / corrupt
    (demos_dir / "wrongname.npz").write_bytes((demos_dir / "demo00.npz").read_bytes())  # holds demo00
    (tmp_path / "bad task name!").mkdir()
    (tmp_path / "place_spoon" / "model.msgpack").write_bytes(b"nonsense")
    again = DemoStore(tmp_path)
    assert again.load() == ["place_spoon"]
    assert again.names("place_spoon") == ["demo00"]
    msgs = dict(again.problems)
    assert "not a readable .npz" in msgs[str(demos_dir / "demo01.npz")]
    assert "expected place_spoon/wrongname" in msgs[str(demos_dir / "wrongname.npz")]
    assert any("not a task folder" in m for m in msgs.values())
    assert again.load_update("place_spoon") is None
    assert any("unreadable model" in m for m in dict(again.problems).values())


def test_invalid_demo_is_refused_and_nothing_written(tmp_path):
    st = DemoStore(tmp_path)
    d = make_demos(1)[0]
    d.points["spoon"][3, 5, 0] = np.nan
    with pytest.raises(TrajectoryError, match="points/spoon"):
        st.add(d)
    assert not list(tmp_path.rglob("*.npz"))


def test_reject_moves_aside_and_update_roundtrip(tmp_path):
    st = DemoStore(tmp_path)
    for d in make_demos(2):
        st.add(d)
    where = st.reject("place_spoon", "demo01", "point counts differ")
    assert where.exists() and where.with_suffix(".txt").read_text().startswith("point counts differ")
    assert st.names("place_spoon") == ["demo00"]
    again = DemoStore(tmp_path)
    again.load()
    assert again.names("place_spoon") == ["demo00"]
    up = TaskModelUpdate(model=TaskModel(task="place_spoon", n_demos=1, objects=[], edges=[],
                                         coordination=Coordination(strategy="uncoordinated_unimanual")), revision=7)
    st.save_update(up)
    assert DemoStore(tmp_path).load_update("place_spoon").revision == 7


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    p = tmp_path / "x.bin"
    atomic_write(p, b"old")

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write(p, b"new")
    assert p.read_bytes() == b"old" and not list(tmp_path.glob(".*.tmp"))
