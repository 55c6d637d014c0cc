"""The canonical store: references survive a round trip (with and without a table normal), the first writer
wins, and an unreadable file is named."""
import numpy as np
import pytest

from bikvil_tracking.pipeline import CanonicalRef
from bikvil_tracking.store import CanonicalStore


def ref(up=None, desc=None, source="t/d0"):
    can = np.arange(30, dtype=np.float32).reshape(10, 3) / 100
    return CanonicalRef("kettle", "kettle", can, desc, source, up)


def test_round_trip_keeps_points_descriptors_and_table_normal(tmp_path):
    st = CanonicalStore(tmp_path)
    up = np.array([0.0, -0.6, -0.8])
    desc = np.ones((10, 4), np.float32)
    assert st.commit("t", {"kettle": ref(up, desc), "cup": CanonicalRef("cup", "cup", ref().canonical, None, "t/d0")}) == []
    back = st.load("t", ["kettle", "cup", "plate"])
    assert set(back) == {"kettle", "cup"}
    k = back["kettle"]
    assert np.allclose(k.canonical, ref().canonical) and np.allclose(k.descriptors, desc) and np.allclose(k.up, up)
    assert k.source == "t/d0" and k.category == "kettle"
    assert back["cup"].up is None and back["cup"].descriptors is None


def test_a_reference_written_before_table_normals_loads_without_one(tmp_path):
    p = tmp_path / "t" / "kettle.npz"
    p.parent.mkdir(parents=True)
    np.savez(p, canonical=ref().canonical, category=np.array("kettle"), source=np.array("t/d0"),
             descriptors=np.zeros((0, 0), np.float32))
    k = CanonicalStore(tmp_path).load("t", ["kettle"])["kettle"]
    assert k.up is None and k.descriptors is None and k.canonical.shape == (10, 3)


def test_the_first_writer_wins(tmp_path):
    st = CanonicalStore(tmp_path)
    assert st.commit("t", {"kettle": ref(source="t/d0")}) == []
    assert st.commit("t", {"kettle": ref(source="t/d1")}) == ["kettle"]
    assert st.load("t", ["kettle"])["kettle"].source == "t/d0"


def test_an_unreadable_reference_is_named(tmp_path):
    p = tmp_path / "t" / "kettle.npz"
    p.parent.mkdir(parents=True)
    p.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"canonical reference .*kettle.npz is unreadable.*delete it"):
        CanonicalStore(tmp_path).load("t", ["kettle"])
