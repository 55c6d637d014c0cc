"""A real ingest server refuses a corpus of malformed uploads with 4xx messages naming the problem, keeps
serving, and loses nothing it had accepted before."""
from __future__ import annotations

import io
import json
import zipfile

import httpx
import numpy as np

from bikvil_shared import trajectory

TOKEN = "s3cret-token"


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _bad_traj(traj_obj, **change) -> bytes:
    d = traj_obj()
    arrays = {"time": d.time, "meta": np.array(json.dumps({"task": "pour", "demo": "t0"}))}
    arrays.update({f"points/{k}": v for k, v in d.points.items()})
    arrays.update({f"hands/{k}": v for k, v in d.hands.items()})
    arrays.update(change)
    return _npz(**arrays)


def corpus(bundle_parts, zipper, traj_obj):
    """(name, request kwargs, expected status, words the message must contain)."""
    good = bundle_parts()

    def without(*names, **replace):
        f = {k: v for k, v in good.items() if k not in names}
        f.update(replace)
        return zipper(f)

    meta = json.loads(good["meta.json"])
    truncated = zipper(good)[:-300]
    slip = zipper({**good, "../../evil.txt": b"x"})
    absolute = zipper({**good, "/etc/evil": b"x"})
    bomb = zipper({**good, "rgb/huge.bin": bytes(30 << 20)})
    stored = bytearray(zipper(good, compression=zipfile.ZIP_STORED))
    k = stored.find(good["rgb/000001.png"][40:60])
    stored[k:k + 4] = b"\x00\x01\x02\x03"  # flip bytes inside a member: its CRC no longer matches
    nan_points = _bad_traj(traj_obj, **{"points/cup": np.full((5, 6, 3), np.nan, np.float32)})
    bad_shape = _bad_traj(traj_obj, **{"hands/left_hand": np.zeros((5, 20, 3), np.float32)})
    unknown_key = _bad_traj(traj_obj, **{"extra": np.zeros(3)})
    mm_units = _bad_traj(traj_obj, **{"points/cup": np.full((5, 6, 3), 900.0, np.float32)})
    return [
        ("not an archive", dict(data=b"hello, this is text"), 400, ["neither a zip"]),
        ("empty file", dict(data=b""), 400, ["empty"]),
        ("truncated zip", dict(data=truncated), 400, ["zip"]),
        ("corrupt member", dict(data=bytes(stored)), 400, ["rgb/000001.png", "corrupt"]),
        ("zip-slip", dict(data=slip), 400, ["zip-slip", "evil.txt"]),
        ("absolute member", dict(data=absolute), 400, ["/etc/evil"]),
        ("decompression bomb", dict(data=bomb), 413, ["compression ratio", "rgb/huge.bin"]),
        ("too large", dict(data=b"PK" + bytes(3 << 20)), 413, ["limit"]),
        ("missing meta.json", dict(data=without("meta.json")), 400, ["meta.json", "missing"]),
        ("meta.json not JSON", dict(data=without(**{"meta.json": b"{oops"})), 400, ["meta.json", "invalid JSON"]),
        ("missing camera.json", dict(data=without("camera.json")), 400, ["camera.json"]),
        ("bad task name", dict(data=zipper(good), task="pour/../x"), 400, ["task name"]),
        ("task mismatch", dict(data=zipper(good), task="stack"), 400, ["meta.json says task", "stack"]),
        ("no token", dict(data=zipper(good), token=""), 401, ["token"]),
        ("wrong token", dict(data=zipper(good), token="guess"), 401, ["token is wrong"]),
        ("npz with NaN", dict(data=nan_points, filename="t.npz"), 400, ["points/cup", "NaN"]),
        ("npz wrong shape", dict(data=bad_shape, filename="t.npz"), 400, ["hands/left_hand", "shape"]),
        ("npz unknown key", dict(data=unknown_key, filename="t.npz"), 400, ["extra", "unknown key"]),
        ("npz in millimetres", dict(data=mm_units, filename="t.npz"), 400, ["points/cup", "metres"]),
        ("missing form field task", dict(data=zipper(good), task=None), 422, ["task"]),
        ("unknown hand", dict(data=without(**{"meta.json": json.dumps({**meta, "hands": ["third_hand"]}).encode()})),
         400, ["third_hand"]),
        ("frame-count mismatch", dict(data=without("depth/000003.png")), 400, ["frame counts differ"]),
        ("hands.npz wrong shape", dict(data=without(**{"hands.npz": _npz(right_hand=np.zeros((2, 21, 3)))})),
         400, ["hands.npz", "right_hand"]),
        ("mask id unknown", dict(data=without(**{"masks/000000.png": _mask_png(7)})), 400, ["object id 7"]),
        ("corrupt png", dict(data=without(**{"rgb/000000.png": b"\x89PNG broken"})), 400, ["rgb/000000.png"]),
    ]


def _mask_png(value: int) -> bytes:
    import cv2
    return cv2.imencode(".png", np.full((48, 64), value, np.uint8))[1].tobytes()


def test_corpus_rejected_and_server_keeps_serving(ingest_server, bundle_parts, zipper, traj_obj, make_traj):
    srv = ingest_server(BIKVIL_INGEST_TOKEN=TOKEN, BIKVIL_INGEST_MAX_UPLOAD_MB="2",
                        BIKVIL_INGEST_REPUBLISH_ON_START="0")
    # accepted before the attack: one bundle, one trajectory
    first = srv.upload(zipper(bundle_parts(seed=1)), token=TOKEN)
    assert first.status_code == 201, first.text
    t1 = srv.upload(make_traj(seed=1), filename="t1.npz", token=TOKEN)
    assert t1.status_code == 201, t1.text
    cases = corpus(bundle_parts, zipper, traj_obj)
    assert len(cases) >= 15
    for name, kw, status, words in cases:
        kw = dict(kw)
        kw.setdefault("token", TOKEN)
        r = srv.upload(kw.pop("data"), **kw)
        assert r.status_code == status, f"{name}: {r.status_code} {r.text}"
        body = r.json()
        assert body["error"] and body["message"], name
        for w in words:
            assert w.lower() in body["message"].lower(), f"{name}: {w!r} not in {body['message']!r}"
        assert "Traceback" not in r.text
    # missing file field, and a body that is not multipart at all
    r = httpx.post(f"{srv.url}/v1/demos", data={"task": "pour"}, headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 422 and "file" in r.json()["message"]
    r = httpx.post(f"{srv.url}/v1/demos", content=b"garbage", headers={"Authorization": f"Bearer {TOKEN}",
                                                                        "Content-Type": "multipart/form-data"})
    assert 400 <= r.status_code < 500, r.text
    # still serving: a valid upload works, earlier demos are listed, nothing else was stored
    ok = srv.upload(zipper(bundle_parts(seed=2)), token=TOKEN)
    assert ok.status_code == 201, ok.text
    auth = {"Authorization": f"Bearer {TOKEN}"}
    tasks = httpx.get(f"{srv.url}/v1/tasks", headers=auth).json()
    ids = {d["id"] for t in tasks for d in t["demos"]}
    assert ids == {first.json()["id"], t1.json()["id"], ok.json()["id"]}
    assert httpx.get(f"{srv.url}/v1/demos/{first.json()['id']}", headers=auth).json()["task"] == "pour"
    r = httpx.get(f"{srv.url}/v1/demos/nope", headers=auth)
    assert r.status_code == 404 and "nope" in r.json()["message"]
    assert httpx.get(f"{srv.url}/healthz").json()["demos"] == 3
    blobs = list((srv.env_path() / "ingest" / "blobs").glob("*"))
    assert len([b for b in blobs if not b.name.startswith(".")]) == 3


def test_duplicate_stored_once_and_other_task_conflicts(ingest_server, make_bundle):
    srv = ingest_server(BIKVIL_INGEST_REPUBLISH_ON_START="0")
    data = make_bundle(seed=3)
    a, b = srv.upload(data), srv.upload(data, filename="again.zip")
    assert a.status_code == 201 and b.status_code == 200
    assert a.json()["id"] == b.json()["id"] and b.json()["duplicate"] is True
    assert len(list((srv.env_path() / "ingest" / "blobs").glob("*.zip"))) == 1
    c = srv.upload(make_bundle(seed=3, task="other"), task="other")
    assert c.status_code == 201  # other content (meta differs)
    r = srv.upload(data, task="stack")
    assert r.status_code in (400, 409)


    # OpenAPI docs are served
    assert httpx.get(f"{srv.url}/docs").status_code == 200
    paths = httpx.get(f"{srv.url}/openapi.json").json()["paths"]
    assert {"/v1/demos", "/v1/demos/{demo_id}", "/v1/tasks", "/v1/tasks/{task}/model", "/healthz"} <= set(paths)


def test_trajectory_roundtrip_matches_format(make_traj):
    d = trajectory.load(make_traj())
    assert d.T == 5 and "cup" in d.points
    assert zipfile.is_zipfile(io.BytesIO(make_traj()))
