"""A full disk under a real ingest process (its data dir on a small tmpfs): 507, no server path in the answer,
nothing half-written, the index unchanged, and the same upload accepted as new once there is room."""
from __future__ import annotations

import json
import os
import subprocess

import httpx
import numpy as np
import pytest
from helpers import wait_for
from sec_helpers import start_ingest

from bikvil_shared import trajectory

TOKEN = "enospc-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PAGE = 4096


def _traj(seed: int, T: int) -> bytes:
    rng = np.random.default_rng(seed)   # random floats: the npz does not compress
    return trajectory.to_bytes(trajectory.Demo(
        task="pour", demo=f"t{seed}", time=np.arange(T) / 10.0,
        points={"cup": rng.normal(0, 0.1, (T, 100, 3)).astype(np.float32)}, hands={}, categories={"cup": "cup"}))


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs mounted for this test (root only)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m,mode=0755", "tmpfs", str(mnt)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}): run as root to test a full disk")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def _demo_ids(store):
    """The demos the index holds (their records' stage and attempt fields change as the state machine retries
    the first demo's hand-over, with no learner here)."""
    return sorted(json.loads((store / "index.json").read_text())["demos"])


def _listing(root):
    """The store's files once no index rewrite is in flight: the state machine rewrites the index atomically
    (``.index.json.*.tmp``, then a rename) in the background while it retries the hand-over, so a listing may
    catch one for a moment; one still there after 5 s is listed (left behind, which the test forbids)."""
    def files():
        return sorted(str(p.relative_to(root)) for p in root.rglob("*"))
    wait_for(lambda: not any(f.startswith(".index.json.") and f.endswith(".tmp") for f in files()), 5.0)
    return files()


def _upload(url: str, data: bytes, name: str) -> httpx.Response:
    return httpx.post(f"{url}/v1/demos", data={"task": "pour"}, files={"file": (name, data)}, headers=AUTH,
                      timeout=60)


def test_full_disk_is_507_nothing_kept_and_retry_is_new(small_disk, procs, tmp_path):
    data = small_disk / "data"
    proc, url = start_ingest(procs, dict(os.environ), data, tmp_path / "ingest.log", BIKVIL_INGEST_TOKEN=TOKEN)
    store = data / "ingest"
    ok = _upload(url, _traj(1, 5), "small.npz")
    assert ok.status_code == 201, ok.text
    index = _demo_ids(store)
    before = _listing(store)

    # 1. the blob does not fit
    big = _traj(2, 2000)                       # ~2.4 MB, more than the disk
    r = _upload(url, big, "big.npz")
    assert r.status_code == 507, r.text
    body = r.json()
    assert body["error"] == "insufficient_storage" and "nothing was stored" in body["message"]
    assert str(small_disk) not in r.text and "/ingest" not in r.text
    assert _demo_ids(store) == index and _listing(store) == before   # no temp file left
    assert len(httpx.get(f"{url}/v1/tasks", headers=AUTH).json()[0]["demos"]) == 1
    assert "refused (507 insufficient_storage)" in proc.text()

    # 2. the blob fits but the index does not: the blob is removed again, the index is the old one
    filler = small_disk / "filler"
    mid = _traj(3, 600)
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    need = -(-len(mid) // PAGE) * PAGE
    filler.write_bytes(b"\0" * max(0, free - need))
    r = _upload(url, mid, "mid.npz")
    assert r.status_code == 507, r.text
    assert _demo_ids(store) == index and _listing(store) == before
    filler.unlink()

    # 3. room again: the same uploads are new demos (not "duplicate" of something never queued)
    subprocess.run(["mount", "-o", "remount,size=32m", str(small_disk)], check=True)
    for payload, name in ((big, "big.npz"), (mid, "mid.npz")):
        r = _upload(url, payload, name)
        assert r.status_code == 201 and r.json()["duplicate"] is False, r.text
    assert len(httpx.get(f"{url}/v1/tasks", headers=AUTH).json()[0]["demos"]) == 3
