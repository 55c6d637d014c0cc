"""Bus: typed pub/sub through a real router, bad payloads rejected, queries, liveliness."""

import msgspec
import numpy as np

from bikvil_proto import Ack, ErrorReply, NDArray, Progress, encode
from helpers import wait_for, wait_queryable, wait_subscribed




def test_pubsub_and_rejection(make_bus):
    a, b = make_bus("a"), make_bus("b")
    got = []
    b.subscribe("bikvil/test/progress", lambda k, m: got.append(m), Progress)
    assert wait_subscribed(a, "bikvil/test/progress")
    pub = a.publisher("bikvil/test/progress")
    pub.put(b"\xc1 not msgpack")                       # malformed
    pub.put(encode(Ack(message="wrong type")))         # wrong-typed
    pub.put(msgspec.msgpack.encode({"type": "progress.v1", "job": 3, "stage": "x", "done": 1, "total": 2}))
    pub.put(Progress(job="j", stage="s", done=1, total=2))
    assert wait_for(lambda: len(got) == 1 and sum(b.rejected.values()) == 3)
    assert got[0].job == "j"
    # the subscriber still works after rejecting
    pub.put(Progress(job="k", stage="s", done=2, total=2))
    assert wait_for(lambda: len(got) == 2)


def test_query_reply_and_error(make_bus):
    a, b = make_bus("a"), make_bus("b")

    def handler(key, req):
        if req.done < 0:
            raise ValueError("done must be >= 0")
        return Ack(message=f"got {req.job}")

    a.queryable("bikvil/test/q", handler, Progress)
    assert wait_queryable(b, "bikvil/test/q")
    rep = b.request("bikvil/test/q", Progress(job="x", stage="s", done=1, total=1))
    assert isinstance(rep, Ack) and rep.message == "got x"
    rep = b.request("bikvil/test/q", Progress(job="x", stage="s", done=-1, total=1))
    assert isinstance(rep, ErrorReply) and "done must be" in rep.message
    rep = b.request("bikvil/test/q", b"garbage")
    assert isinstance(rep, ErrorReply) and rep.code == "bad_request"


def test_large_payload_byte_equal(make_bus):
    a, b = make_bus("a"), make_bus("b")
    got = []
    b.subscribe("bikvil/test/big", lambda k, m: got.append(m), NDArray)
    assert wait_subscribed(a, "bikvil/test/big")
    arr = np.random.default_rng(0).integers(0, 255, 20_000_000, dtype=np.uint8)
    a.publisher("bikvil/test/big", block=True).put(NDArray.from_numpy(arr))
    assert wait_for(lambda: got, timeout=20)
    assert got[0].data == arr.tobytes()


def test_liveliness(make_bus):
    a, b = make_bus("a"), make_bus("watcher")
    svc = make_bus("worker", instance="worker-1")
    assert wait_for(lambda: ("worker", "worker-1") in a.alive())
    svc.close()
    assert wait_for(lambda: ("worker", "worker-1") not in a.alive(), timeout=5)
